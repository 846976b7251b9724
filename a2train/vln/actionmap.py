"""Free-form actions (what an LLM may invent: "ascend", "walk_along", "approach") → the five.

The lexicon of the rule parser decides first; failing that, embedding similarity to
short prototype phrases of each action picks the nearest: CLIP's text encoder when
weights are given (the paper used BERT), else character n-gram TF-IDF, which needs no
model. Every mapping is returned as an :class:`ActionMapping` so that it can be reported.

>>> mapper = ActionMapper()
>>> mapper.map("goTo").method, mapper.map("ascend").action, mapper.map("walk_past").method
('exact', 'goThrough', 'lexicon')
"""

from __future__ import annotations

import math
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, Sequence

import numpy as np

from .rules import action_of_phrase
from .subtask import ACTIONS

PROTOTYPES: dict[str, tuple[str, ...]] = {
    "goTo": ("go to", "walk to", "stop at", "wait by", "stand next to", "walk toward", "until you reach",
             "reach", "approach", "arrive at", "navigate to", "move to", "head to", "find"),
    "goPast": ("walk past", "go by", "pass", "go around", "walk behind", "walk along", "pass by", "bypass",
               "go beside", "skirt around", "circle"),
    "goInto": ("enter", "go into", "step inside", "walk into", "go in", "get into", "move into", "step in"),
    "goThrough": ("go through", "cross", "walk across", "walk down the hallway", "go up the stairs",
                  "climb", "follow the corridor", "traverse", "pass through", "go down the stairs"),
    "exit": ("exit", "leave", "walk out of", "go out the door", "get out", "step outside", "go outside",
             "depart"),
}
"""Short phrases that say each action; the embedding fallback compares against them."""

NGRAM_RANGE = (2, 4)
"""Character n-gram lengths of the TF-IDF fallback (on ``" phrase "`` with word boundaries)."""


@dataclass(frozen=True)
class ActionMapping:
    """How one free-form action became one of the five.

    ``method`` is ``exact`` (already one of the five, up to case and separators),
    ``lexicon`` (the rule parser's verb / preposition lexicon), ``tfidf`` or ``clip``
    (nearest prototype phrase; ``score`` is its cosine similarity, ``nearest`` the phrase).
    """

    source: str
    action: str
    method: str
    score: float | None = None
    nearest: str | None = None

    def to_dict(self) -> dict:
        return {"from": self.source, "to": self.action, "method": self.method, "score": self.score,
                "nearest": self.nearest}


class TextEmbedder(Protocol):
    name: str

    def embed(self, texts: Sequence[str]) -> np.ndarray:
        """Texts → (n, D) float32 embeddings (any scale: they are normalised by the caller)."""


def _plain(text: str) -> str:
    text = re.sub(r"([a-z])([A-Z])", r"\1 \2", text)
    return " ".join(re.sub(r"[^a-z]+", " ", text.lower()).split())


class TfidfEmbedder:
    """Character n-gram TF-IDF fitted on a fixed vocabulary of phrases (the prototypes)."""

    name = "tfidf"

    def __init__(self, corpus: Sequence[str], ngram_range: tuple[int, int] = NGRAM_RANGE):
        self.ngram_range = ngram_range
        docs = [self._grams(t) for t in corpus]
        df = Counter(g for d in docs for g in set(d))
        self.vocab = {g: k for k, g in enumerate(sorted(df))}
        n = len(docs)
        self.idf = np.array([math.log((1 + n) / (1 + df[g])) + 1.0 for g in sorted(df)], dtype=np.float32)

    def _grams(self, text: str) -> Counter:
        padded = f" {_plain(text)} "
        lo, hi = self.ngram_range
        return Counter(padded[k:k + m] for m in range(lo, hi + 1) for k in range(len(padded) - m + 1))

    def embed(self, texts: Sequence[str]) -> np.ndarray:
        out = np.zeros((len(texts), len(self.vocab)), dtype=np.float32)
        for row, text in enumerate(texts):
            for g, c in self._grams(text).items():
                col = self.vocab.get(g)
                if col is not None:
                    out[row, col] = (1.0 + math.log(c)) * self.idf[col]
        return out


class ClipTextEmbedder:
    """open_clip's text tower, offline (weights from a file or a tag already in the cache)."""

    name = "clip"

    def __init__(self, clip_model: str, weights: Path | None = None, pretrained: str | None = None):
        import open_clip

        from a2data.embed import load_clip

        self.model, _, self.meta = load_clip(clip_model, weights=weights, pretrained=pretrained)
        self.tokenizer = open_clip.get_tokenizer(clip_model)

    def embed(self, texts: Sequence[str]) -> np.ndarray:
        import torch

        with torch.no_grad():
            return self.model.encode_text(self.tokenizer([_plain(t) for t in texts])).float().numpy()


class ActionMapper:
    """Maps free-form action strings to :data:`~a2train.vln.subtask.ACTIONS` (see the module doc)."""

    def __init__(self, embedder: TextEmbedder | None = None):
        self._phrases = [(a, p) for a in ACTIONS for p in PROTOTYPES[a]]
        self.embedder = embedder or TfidfEmbedder([p for _, p in self._phrases])
        self._prototypes = self._unit(self.embedder.embed([p for _, p in self._phrases]))
        self._exact = {a.lower(): a for a in ACTIONS}

    @staticmethod
    def _unit(v: np.ndarray) -> np.ndarray:
        norm = np.linalg.norm(v, axis=1, keepdims=True)
        return v / np.maximum(norm, 1e-12)

    def map(self, source: str) -> ActionMapping:
        """One free-form action → its mapping (never fails: the nearest prototype wins)."""
        key = re.sub(r"[^a-z]", "", source.lower())
        if key in self._exact:
            return ActionMapping(source, self._exact[key], "exact")
        lexical = action_of_phrase(source)
        if lexical is not None:
            return ActionMapping(source, lexical, "lexicon")
        sims = self._unit(self.embedder.embed([source])) @ self._prototypes.T
        best = int(np.argmax(sims[0]))
        action, phrase = self._phrases[best]
        return ActionMapping(source, action, self.embedder.name, round(float(sims[0, best]), 4), phrase)
