"""VLN episodes on generated houses: chains of action sub-tasks (:mod:`.chain`), their
template instructions (:mod:`.instructions`), storage (:mod:`.record`) and the VLN-CE
R2R-Habitat export (:mod:`.vlnce`)."""

from .chain import VLN_ACTION, VLNConfig, sample_vln_episodes
from .record import VLN_SCHEMA, VLNRecord, VLNSubTask, read_vln_shard, write_vln_shard

__all__ = ["VLN_ACTION", "VLN_SCHEMA", "VLNConfig", "VLNRecord", "VLNSubTask", "read_vln_shard",
           "sample_vln_episodes", "write_vln_shard"]
