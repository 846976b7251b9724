import sys
from pathlib import Path

# tests/ helpers (scene fixtures, format writers) import as plain modules
sys.path.insert(0, str(Path(__file__).parent))
