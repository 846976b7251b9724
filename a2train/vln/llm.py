"""LLM parser: any OpenAI-compatible chat-completions endpoint (hosted APIs, vLLM, llama.cpp, Ollama).

The prompt follows the paper's best design: a handful of correct parsing examples and
no long definitions. Temperature 0; the answer must be strict JSON
``{"subtasks": [["action", "landmark"], ...]}`` (objects ``{"action", "landmark"}``
are accepted as items too) and is checked on receipt; a malformed answer, a 5xx / 429
or a timeout is retried with exponential back-off, then reported as an
:class:`LLMError`. Validated answers are cached on disk under a key of
(model, prompt, instruction), so a parse is reproducible and free the second time.
Actions the model invents are mapped to the five by :class:`~a2train.vln.actionmap.ActionMapper`
and each mapping is reported.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import threading
import time
import urllib.error
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from a2data.errors import InputError

from .actionmap import ActionMapper, ActionMapping, ClipTextEmbedder
from .rules import kind_of
from .subtask import SubTask, head_noun

PROMPT_VERSION = 1
"""Bumped whenever the prompt text changes (it is part of the cache key anyway)."""

SYSTEM_PROMPT = (
    "Parse a navigation instruction into the ordered sub-tasks the agent performs. "
    "Each sub-task is [action, landmark] with action one of goTo, goPast, goInto, goThrough, exit. "
    "Landmarks are short lower-case noun phrases without articles. Turning or walking with no landmark "
    "gives no sub-task. Answer with JSON only: {\"subtasks\": [[action, landmark], ...]}."
)
"""The instruction to the model: one paragraph, the rest is shown by the examples."""

EXAMPLES: tuple[tuple[str, list[list[str]]], ...] = (
    ("Exit the bedroom, walk past the couch and stop at the fridge.",
     [["exit", "bedroom"], ["goPast", "couch"], ["goTo", "fridge"]]),
    ("Go up the stairs and turn left at the top. Walk past the fireplace and into the dining room. Wait there.",
     [["goThrough", "stairs"], ["goPast", "fireplace"], ["goInto", "dining room"]]),
    ("Leave the study and walk down the corridor. Turn right at the bookshelf and wait next to the piano.",
     [["exit", "study"], ["goThrough", "corridor"], ["goTo", "bookshelf"], ["goTo", "piano"]]),
    ("Walk toward the red chair, then walk around it and through the archway. Stop once you have passed the two plants.",
     [["goPast", "red chair"], ["goThrough", "archway"], ["goPast", "two plants"]]),
    ("Walk down the hall until you reach the bathroom. Go in and wait by the tub.",
     [["goThrough", "hall"], ["goInto", "bathroom"], ["goTo", "tub"]]),
    ("Turn left and go straight.", []),
)
"""Correct parses shown to the model as earlier turns of the conversation."""


MAX_REPLY_BYTES = 1 << 20
"""Largest reply read from the endpoint (an answer is a few hundred bytes)."""
MAX_LANDMARK_CHARS = 100
"""Longest landmark accepted from the model (landmarks are short noun phrases)."""
MAX_ACTION_CHARS = 40
"""Longest action name accepted from the model (it is mapped to one of five)."""


class LLMError(InputError):
    """The endpoint gave no valid answer (after the retries): names the URL and what went wrong."""


class LLMUnreachable(LLMError):
    """Nothing answers at the URL (connection refused, unknown host): not retried, and a file
    parse stops at once rather than writing an error line per instruction."""


@dataclass(frozen=True)
class LLMConfig:
    """How to reach the chat-completions endpoint and how patient to be."""

    url: str = "http://127.0.0.1:8000/v1"
    """Base URL of the OpenAI-compatible API (``.../v1``) or the full ``.../chat/completions`` URL."""
    model: str = "gpt-3.5-turbo"
    """Model name sent in the request."""
    api_key_env: str = "OPENAI_API_KEY"
    """Environment variable holding the API key (sent as ``Authorization: Bearer``; unset: no header)."""
    timeout_s: float = 60.0
    """Seconds to wait for one answer before it counts as failed."""
    retries: int = 3
    """Further attempts after a failed one (timeout, 5xx / 429, malformed answer)."""
    backoff_s: float = 1.0
    """Wait before the first retry; doubled before each next one."""
    max_tokens: int = 512
    """Answer length limit sent to the model."""
    temperature: float = 0.0
    """Sampling temperature (0: the same answer for the same prompt)."""
    cache_dir: Path | None = Path("~/.cache/a2train/parse")
    """Where validated answers are kept (``None``: no cache)."""
    clip_model: str | None = None
    """open_clip model whose text tower maps invented actions (``None``: character n-gram TF-IDF)."""
    clip_weights: Path | None = None
    """Weights file for ``clip_model`` (else its default tag must already be in open_clip's cache)."""

    def __post_init__(self) -> None:
        import math

        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise InputError(f"--llm-timeout must be a finite number of seconds > 0, got {self.timeout_s}")
        if not (math.isfinite(self.backoff_s) and self.backoff_s >= 0):
            raise InputError(f"LLM back-off must be a finite number of seconds >= 0, got {self.backoff_s}")
        if not 0 <= self.retries <= 100:
            raise InputError(f"--llm-retries must be in 0..100, got {self.retries}")


@dataclass(frozen=True)
class LLMParse:
    """One parse with what it took: the sub-tasks, the action mappings, whether it came from the cache."""

    subtasks: list[SubTask]
    mappings: list[ActionMapping] = field(default_factory=list)
    cached: bool = False
    attempts: int = 0


def messages(instruction: str) -> list[dict]:
    """The chat: system prompt, the examples as user/assistant turns, then the instruction."""
    chat = [{"role": "system", "content": SYSTEM_PROMPT}]
    for text, parse in EXAMPLES:
        chat.append({"role": "user", "content": text})
        chat.append({"role": "assistant", "content": json.dumps({"subtasks": parse})})
    chat.append({"role": "user", "content": instruction})
    return chat


def validate_answer(content: object) -> list[tuple[str, str]]:
    """The model's answer text → ``[(action, landmark), ...]``; raises ValueError saying what is wrong."""
    if not isinstance(content, str):
        raise ValueError("message content is not a string")
    text = content.strip()
    if text.startswith("```"):
        text = text.strip("`").removeprefix("json").strip()
    try:
        value = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"not JSON ({e.msg} at line {e.lineno} column {e.colno})") from None
    except RecursionError:
        raise ValueError("JSON nested too deep") from None
    if not isinstance(value, dict) or not isinstance(value.get("subtasks"), list):
        raise ValueError('expected an object {"subtasks": [...]}')
    out = []
    for k, item in enumerate(value["subtasks"]):
        if isinstance(item, dict):
            item = [item.get("action"), item.get("landmark")]
        if not (isinstance(item, list) and len(item) == 2 and all(isinstance(v, str) and v.strip() for v in item)):
            raise ValueError(f"subtasks[{k}]: expected [action, landmark] with two non-empty strings, got {item!r}"[:300])
        if not all(v.isprintable() for v in item):
            raise ValueError(f"subtasks[{k}]: control characters in {item!r}"[:300])
        if len(item[0]) > MAX_ACTION_CHARS or len(item[1]) > MAX_LANDMARK_CHARS:
            raise ValueError(f"subtasks[{k}]: an action of {len(item[0])} or a landmark of {len(item[1])} characters "
                             f"(at most {MAX_ACTION_CHARS} / {MAX_LANDMARK_CHARS})")
        out.append((item[0].strip(), " ".join(item[1].lower().split())))
    return out


def _endpoint(url: str) -> str:
    url = url.rstrip("/")
    return url if url.endswith("/chat/completions") else url + "/chat/completions"


def _locate(instruction: str, landmark: str, start: int) -> tuple[int, int] | None:
    low = instruction.lower()
    for needle in (landmark, head_noun(landmark)):
        if needle:
            k = low.find(needle, start)
            if k < 0:
                k = low.find(needle)
            if k >= 0:
                return k, k + len(needle)
    return None


def _read_reply(request, timeout_s: float, deadline: float) -> bytes:
    """The whole reply body of ``request``: each read within ``timeout_s``, all of it by
    ``deadline`` (:func:`time.monotonic`) and at most :data:`MAX_REPLY_BYTES`."""
    chunks, size = [], 0
    with urllib.request.urlopen(request, timeout=timeout_s) as response:
        while True:
            if time.monotonic() > deadline:
                raise TimeoutError("request took longer than timeout_s")
            chunk = response.read1(1 << 16)
            if not chunk:
                break
            size += len(chunk)
            if size > MAX_REPLY_BYTES:
                raise ValueError(f"reply longer than {MAX_REPLY_BYTES} bytes")
            chunks.append(chunk)
    return b"".join(chunks)


class LLMParser:
    """Parses instructions with a chat-completions endpoint (see the module doc)."""

    name = "llm"

    def __init__(self, config: LLMConfig, mapper: ActionMapper | None = None,
                 sleep: Callable[[float], None] = time.sleep):
        self.config = config
        if mapper is None:
            embedder = ClipTextEmbedder(config.clip_model, config.clip_weights) if config.clip_model else None
            mapper = ActionMapper(embedder)
        self.mapper = mapper
        self._sleep = sleep
        self.requests_sent = 0

    # ------------------------------------------------------------------ cache
    def cache_key(self, instruction: str) -> str:
        prompt = messages("")[:-1]
        blob = json.dumps({"model": self.config.model, "prompt": prompt, "instruction": instruction,
                           "temperature": self.config.temperature}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()

    def _cache_path(self, instruction: str) -> Path | None:
        if self.config.cache_dir is None:
            return None
        key = self.cache_key(instruction)
        return Path(self.config.cache_dir).expanduser() / key[:2] / f"{key}.json"

    def _cached(self, path: Path | None) -> str | None:
        if path is None or not path.is_file():
            return None
        try:
            content = json.loads(path.read_text(encoding="utf-8"))["content"]
            validate_answer(content)
            return content
        except (OSError, ValueError, KeyError, TypeError, RecursionError):
            return None                     # a damaged entry is asked again and rewritten

    def _store(self, path: Path | None, instruction: str, content: str) -> None:
        if path is None:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(json.dumps({"model": self.config.model, "instruction": instruction, "content": content}),
                       encoding="utf-8")
        os.replace(tmp, path)

    # ------------------------------------------------------------------ request
    def _request(self, instruction: str) -> str:
        body = json.dumps({"model": self.config.model, "messages": messages(instruction),
                           "temperature": self.config.temperature, "max_tokens": self.config.max_tokens}).encode()
        headers = {"Content-Type": "application/json"}
        key = os.environ.get(self.config.api_key_env)
        if key:
            headers["Authorization"] = f"Bearer {key}"
        request = urllib.request.Request(_endpoint(self.config.url), data=body, headers=headers, method="POST")
        self.requests_sent += 1
        # timeout_s bounds the whole request, not each read: a server that drips one byte a
        # second, in its headers or its body, would otherwise keep every read inside a
        # per-read timeout for ever. urllib offers no socket to close while it reads the
        # headers, so the request runs in a thread that is given up at the deadline (it ends
        # at its own next read timeout, or when the server closes).
        deadline = time.monotonic() + self.config.timeout_s
        outcome: dict = {}

        def fetch() -> None:
            try:
                outcome["body"] = _read_reply(request, self.config.timeout_s, deadline)
            except BaseException as error:  # handed to the caller's thread below
                outcome["error"] = error

        worker = threading.Thread(target=fetch, name="llm-request", daemon=True)
        worker.start()
        worker.join(self.config.timeout_s)
        if worker.is_alive():
            raise TimeoutError("request took longer than timeout_s")
        if "error" in outcome:
            raise outcome["error"]
        try:
            reply = json.loads(outcome["body"].decode("utf-8"))
        except RecursionError:
            raise ValueError("reply JSON nested too deep") from None
        try:
            return reply["choices"][0]["message"]["content"]
        except (KeyError, IndexError, TypeError):
            raise ValueError("reply has no choices[0].message.content") from None

    def _answer(self, instruction: str) -> tuple[list[tuple[str, str]], int]:
        url = _endpoint(self.config.url)
        problem = ""
        attempts = 0
        for attempt in range(self.config.retries + 1):
            if attempt:
                self._sleep(self.config.backoff_s * 2 ** (attempt - 1))
            attempts += 1
            try:
                content = self._request(instruction)
                pairs = validate_answer(content)
            except urllib.error.HTTPError as e:
                problem = f"HTTP {e.code} {e.reason}"
                if e.code < 500 and e.code != 429:
                    raise LLMError(f"{url}: {problem}: {e.read()[:300].decode('utf-8', 'replace')}") from None
                continue
            except (urllib.error.URLError, socket.timeout, TimeoutError, ConnectionError) as e:
                reason = getattr(e, "reason", e)
                if isinstance(reason, (ConnectionRefusedError, socket.gaierror)):  # no server: waiting will not help
                    raise LLMUnreachable(f"{url}: cannot connect ({reason}); is the server running? "
                                         f"(--llm-url; --parser rules needs none)") from None
                problem = f"no answer within {self.config.timeout_s:g} s" if isinstance(
                    reason, (socket.timeout, TimeoutError)) else f"cannot connect ({reason})"
                continue
            except ValueError as e:             # JSON of the reply or of the answer
                problem = f"malformed answer: {e}"
                continue
            self._store(self._cache_path(instruction), instruction, content)
            return pairs, attempts
        raise LLMError(f"{url} (model {self.config.model}): {problem}, after {attempts} attempts")

    # ------------------------------------------------------------------ parse
    def parse_detailed(self, instruction: str) -> LLMParse:
        if not instruction.strip():
            return LLMParse([])
        path = self._cache_path(instruction)
        content = self._cached(path)
        if content is not None:
            pairs, cached, attempts = validate_answer(content), True, 0
        else:
            (pairs, attempts), cached = self._answer(instruction), False
        subtasks, mappings, cursor = [], [], 0
        for action, landmark in pairs:
            mapping = self.mapper.map(action)
            if mapping.method != "exact":
                mappings.append(mapping)
            span = _locate(instruction, landmark, cursor)
            if span is not None:
                cursor = span[1]
            subtasks.append(SubTask(mapping.action, landmark, kind_of(landmark), span))
        return LLMParse(subtasks, mappings, cached, attempts)

    def parse(self, instruction: str) -> list[SubTask]:
        return self.parse_detailed(instruction).subtasks
