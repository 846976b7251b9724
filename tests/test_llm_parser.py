"""The LLM parser end to end against a chat-completions server on 127.0.0.1 started by each test."""

from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from a2train.cli import main
from a2train.vln import parse
from a2train.vln.llm import EXAMPLES, LLMConfig, LLMError, LLMParser, validate_answer

INSTRUCTION = "Exit the bedroom, walk past the couch and stop at the fridge."
GOOD = {"subtasks": [["exit", "bedroom"], ["goPast", "couch"], ["goTo", "fridge"]]}


class ChatServer:
    """Answers POST /v1/chat/completions from a script: one step per request, the last one repeats.

    A step is ``("answer", content)``, ``("status", code)``, ``("sleep", seconds)``, ``("drip",
    seconds)``: a good answer sent one byte every ``seconds``, or ``("drip_headers", seconds)``:
    its status line and headers sent so.
    """

    def __init__(self, steps):
        self.steps = list(steps)
        self.requests: list[dict] = []
        self.headers: list[dict] = []
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                server.requests.append(body)
                server.headers.append(dict(self.headers))
                kind, value = server.steps.pop(0) if len(server.steps) > 1 else server.steps[0]
                if self.path != "/v1/chat/completions":
                    kind, value = "status", 404
                if kind == "sleep":
                    time.sleep(value)
                    kind, value = "answer", json.dumps(GOOD)
                drip = value if kind == "drip" else None
                drip_headers = value if kind == "drip_headers" else None
                if kind in ("drip", "drip_headers"):
                    value = json.dumps(GOOD)
                if kind == "status":
                    self.send_response(value)
                    self.end_headers()
                    self.wfile.write(b'{"error": "scripted"}')
                    return
                reply = {"id": "x", "object": "chat.completion", "model": body["model"],
                         "choices": [{"index": 0, "finish_reason": "stop",
                                      "message": {"role": "assistant", "content": value}}]}
                data = json.dumps(reply).encode()
                try:
                    if drip_headers is not None:
                        head = (f"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\n"
                                f"Content-Length: {len(data)}\r\n\r\n").encode()
                        for i in range(len(head)):
                            self.wfile.write(head[i:i + 1])
                            self.wfile.flush()
                            time.sleep(drip_headers)
                        self.wfile.write(data)
                        return
                    self.send_response(200)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    if drip is not None:
                        for i in range(len(data)):
                            self.wfile.write(data[i:i + 1])
                            self.wfile.flush()
                            time.sleep(drip)
                    else:
                        self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True          # a sleeping handler does not hold up the shutdown
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.httpd.shutdown()
        self.httpd.server_close()


def _parser(server, tmp_path, **kw) -> LLMParser:
    config = LLMConfig(url=server.url, model=kw.pop("model", "test-model"), timeout_s=kw.pop("timeout_s", 5.0),
                       retries=kw.pop("retries", 2), backoff_s=0.01, cache_dir=kw.pop("cache_dir", tmp_path / "cache"), **kw)
    return LLMParser(config)


def test_good_answer(tmp_path, monkeypatch):
    monkeypatch.setenv("A2NAV_TEST_KEY", "secret-key")
    with ChatServer([("answer", json.dumps(GOOD))]) as server:
        parser = _parser(server, tmp_path, api_key_env="A2NAV_TEST_KEY")
        result = parser.parse_detailed(INSTRUCTION)
    assert [(s.action, s.landmark, s.kind) for s in result.subtasks] == [
        ("exit", "bedroom", "region"), ("goPast", "couch", "object"), ("goTo", "fridge", "object")]
    assert [INSTRUCTION[slice(*s.span)] for s in result.subtasks] == ["bedroom", "couch", "fridge"]
    assert result.mappings == [] and not result.cached and result.attempts == 1
    body = server.requests[0]
    assert body["model"] == "test-model" and body["temperature"] == 0
    assert body["messages"][0]["role"] == "system" and body["messages"][-1] == {"role": "user", "content": INSTRUCTION}
    assert len(body["messages"]) == 2 + 2 * len(EXAMPLES)           # the examples are earlier turns
    assert server.headers[0]["Authorization"] == "Bearer secret-key"


def test_malformed_answer_is_retried_then_a_clear_error(tmp_path):
    with ChatServer([("answer", "Sure! Here are the sub-tasks: exit the bedroom")]) as server:
        with pytest.raises(LLMError, match=r"malformed answer: not JSON .* after 3 attempts"):
            _parser(server, tmp_path).parse(INSTRUCTION)
        assert len(server.requests) == 3
    with ChatServer([("answer", '{"subtasks": [["goTo"]]}'), ("answer", "```json\n" + json.dumps(GOOD) + "\n```")]) as server:
        result = _parser(server, tmp_path).parse_detailed(INSTRUCTION)
        assert result.attempts == 2 and len(result.subtasks) == 3
    with pytest.raises(ValueError, match=r"subtasks\[0\]: expected \[action, landmark\]"):
        validate_answer('{"subtasks": [["goTo", ""]]}')
    with pytest.raises(ValueError, match="expected an object"):
        validate_answer('[["goTo", "fridge"]]')


def test_server_error_and_timeout_are_retried_then_a_clear_error(tmp_path):
    with ChatServer([("status", 500)]) as server:
        with pytest.raises(LLMError, match=r"HTTP 500 .*after 3 attempts"):
            _parser(server, tmp_path).parse(INSTRUCTION)
        assert len(server.requests) == 3
    with ChatServer([("status", 503), ("answer", json.dumps(GOOD))]) as server:
        assert len(_parser(server, tmp_path).parse(INSTRUCTION)) == 3
    with ChatServer([("sleep", 1.0)]) as server:                 # (no cache: the answer above is in it)
        with pytest.raises(LLMError, match=r"no answer within 0.2 s, after 2 attempts"):
            _parser(server, tmp_path, timeout_s=0.2, retries=1, cache_dir=None).parse(INSTRUCTION)
        assert len(server.requests) == 2
    with ChatServer([("status", 401)]) as server:              # not worth retrying
        with pytest.raises(LLMError, match="HTTP 401"):
            _parser(server, tmp_path, cache_dir=None).parse(INSTRUCTION)
        assert len(server.requests) == 1
    with pytest.raises(LLMError, match="cannot connect"):
        LLMParser(LLMConfig(url="http://127.0.0.1:9/v1", retries=0, cache_dir=None)).parse(INSTRUCTION)


def test_invented_actions_are_mapped_and_reported(tmp_path):
    answer = {"subtasks": [{"action": "leave", "landmark": "Bedroom"}, ["go_upstairs", "stairs"],
                           ["GoTo", "fridge"]]}
    with ChatServer([("answer", json.dumps(answer))]) as server:
        result = _parser(server, tmp_path).parse_detailed("Leave the bedroom, go up the stairs, stop at the fridge.")
    assert [(s.action, s.landmark) for s in result.subtasks] == [
        ("exit", "bedroom"), ("goThrough", "stairs"), ("goTo", "fridge")]
    assert [(m.source, m.action, m.method) for m in result.mappings] == [
        ("leave", "exit", "lexicon"), ("go_upstairs", "goThrough", "tfidf")]
    assert result.mappings[1].score > 0 and result.mappings[1].nearest == "go up the stairs"


def test_cache_makes_the_second_call_free(tmp_path):
    with ChatServer([("answer", json.dumps(GOOD))]) as server:
        first = _parser(server, tmp_path).parse_detailed(INSTRUCTION)
        again = _parser(server, tmp_path).parse_detailed(INSTRUCTION)    # a new parser, the same cache
        assert len(server.requests) == 1
        assert again.cached and again.subtasks == first.subtasks and again.attempts == 0
        _parser(server, tmp_path, model="other-model").parse(INSTRUCTION)   # the key holds the model
        assert len(server.requests) == 2
        assert parse("", parser=_parser(server, tmp_path)) == [] and len(server.requests) == 2
    for entry in (tmp_path / "cache").rglob("*.json"):                  # a damaged entry is asked again
        entry.write_text("{broken")
    with ChatServer([("answer", json.dumps(GOOD))]) as server:
        assert not _parser(server, tmp_path).parse_detailed(INSTRUCTION).cached and len(server.requests) == 1


def test_cli_with_the_llm_parser(tmp_path, capsys):
    answer = {"subtasks": [["exit", "bedroom"], ["walk_past", "couch"], ["goTo", "fridge"]]}
    with ChatServer([("answer", json.dumps(answer))]) as server:
        args = ["parse", "--parser", "llm", "--llm-url", server.url, "--llm-model", "m",
                "--llm-cache", str(tmp_path / "c"), "--llm-retries", "0"]
        assert main([*args, INSTRUCTION]) == 0
        captured = capsys.readouterr()
        assert "2. goPast    couch  (object) [32:37]" in captured.out
        assert "action 'walk_past' → goPast (lexicon)" in captured.err
        src = tmp_path / "r2r.json"
        src.write_text(json.dumps([{"path_id": 4, "instructions": [INSTRUCTION, "Walk past the couch."]}]))
        out = tmp_path / "parsed.jsonl"
        assert main([*args, "--r2r", str(src), "--out", str(out), "--no-progress"]) == 0
        rows = [json.loads(line) for line in out.read_text().splitlines()]
        assert [r["instruction_index"] for r in rows] == [0, 1]
        assert rows[0]["action_mappings"][0]["to"] == "goPast" and len(server.requests) == 2   # first line cached
    with ChatServer([("status", 500)]) as server:
        assert main(["parse", "--parser", "llm", "--llm-url", server.url, "--no-llm-cache", "--llm-retries", "0",
                     INSTRUCTION]) == 2
        err = capsys.readouterr().err
        assert "a2train parse: error:" in err and "HTTP 500" in err and "Traceback" not in err


def test_invented_actions_mapped_with_a_clip_text_tower(tmp_path):
    """The CLIP path with a weights file: a tiny open_clip config, its random weights saved and loaded."""
    open_clip = pytest.importorskip("open_clip")
    import torch

    from a2train.vln.actionmap import ActionMapper, ClipTextEmbedder

    name = "a2nav-test-tiny-clip"
    config = tmp_path / f"{name}.json"
    config.write_text(json.dumps({
        "embed_dim": 16,
        "vision_cfg": {"image_size": 32, "layers": 1, "width": 16, "patch_size": 16, "head_width": 8},
        "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 16, "heads": 2, "layers": 1}}))
    open_clip.add_model_config(config)
    torch.manual_seed(0)
    weights = tmp_path / "tiny.pt"
    torch.save(open_clip.create_model(name).state_dict(), weights)
    mapper = ActionMapper(ClipTextEmbedder(name, weights=weights))
    m = mapper.map("go_upstairs")
    assert m.method == "clip" and m.action in ("goTo", "goPast", "goInto", "goThrough", "exit") and m.nearest
    assert mapper.map("go_upstairs") == m and mapper.map("climb").method == "lexicon"
    with ChatServer([("answer", json.dumps({"subtasks": [["go_upstairs", "stairs"]]}))]) as server:
        parser = LLMParser(LLMConfig(url=server.url, cache_dir=None), mapper=mapper)
        assert parser.parse_detailed("Go up the stairs.").mappings == [m]


def test_a_server_that_drips_is_bounded_by_the_whole_request_timeout(tmp_path):
    with ChatServer([("drip", 0.05)]) as server:      # each byte well inside the timeout, the reply not
        started = time.monotonic()
        with pytest.raises(LLMError, match=r"no answer within 0.5 s, after 1 attempts"):
            _parser(server, tmp_path, timeout_s=0.5, retries=0, cache_dir=None).parse(INSTRUCTION)
        assert time.monotonic() - started < 3


def test_a_server_that_drips_its_headers_is_bounded_by_the_whole_request_timeout(tmp_path):
    with ChatServer([("drip_headers", 0.05)]) as server:  # the status line alone takes ~0.8 s
        started = time.monotonic()
        with pytest.raises(LLMError, match=r"no answer within 0.5 s, after 1 attempts"):
            _parser(server, tmp_path, timeout_s=0.5, retries=0, cache_dir=None).parse(INSTRUCTION)
        assert time.monotonic() - started < 3


@pytest.mark.parametrize("answer", [["goTo", "fri\x1bdge"], ["go\x07To", "fridge"], ["goTo", "x" * 5000]])
def test_control_characters_and_huge_landmarks_from_the_model_are_refused(answer):
    with pytest.raises(ValueError, match="control characters|characters"):
        validate_answer(json.dumps({"subtasks": [answer]}))


def test_parse_flags_and_outputs_are_checked_before_any_work(tmp_path, capsys):
    r2r = tmp_path / "r2r.json"
    r2r.write_text("[]")
    before = r2r.read_bytes()
    assert main(["parse", "--r2r", str(r2r), "--out", str(r2r)]) == 2
    assert "is the --r2r input itself" in capsys.readouterr().err and r2r.read_bytes() == before
    assert main(["parse", "--r2r", str(r2r), "--out", "."]) == 2
    assert "names a folder" in capsys.readouterr().err
    assert main(["parse", "exit the bedroom", "--parser", "llm", "--llm-timeout", "inf"]) == 2
    assert "--llm-timeout must be" in capsys.readouterr().err
    cache = tmp_path / "afile"
    cache.write_text("")
    assert main(["parse", "exit the bedroom", "--parser", "llm", "--llm-cache", str(cache)]) == 2
    assert "--llm-cache" in capsys.readouterr().err


def test_no_server_fails_at_once_and_keeps_the_earlier_output(tmp_path, capsys):
    """Connection refused is not retried (nothing listens: waiting will not help), and a
    file parse stops with one error (exit 2) instead of replacing a good output with error lines."""
    import socket

    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        url = f"http://127.0.0.1:{s.getsockname()[1]}/v1"
    waits = []
    parser = LLMParser(LLMConfig(url=url, retries=3, cache_dir=None), sleep=waits.append)
    with pytest.raises(LLMError, match="cannot connect .*is the server running"):
        parser.parse(INSTRUCTION)
    assert waits == [] and parser.requests_sent == 1
    src = tmp_path / "r2r.json"
    src.write_text(json.dumps([{"path_id": 4, "instructions": [INSTRUCTION, "Walk past the couch."]}]))
    out = tmp_path / "parsed.jsonl"
    assert main(["parse", "--r2r", str(src), "--out", str(out), "--no-progress"]) == 0  # rules: a good file
    good = out.read_text()
    capsys.readouterr()
    code = main(["parse", "--r2r", str(src), "--out", str(out), "--no-progress", "--parser", "llm", "--llm-url", url,
                 "--no-llm-cache"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("error:") == 1 and "Traceback" not in err and "cannot connect" in err
    assert out.read_text() == good and sorted(p.name for p in tmp_path.iterdir()) == ["parsed.jsonl", "r2r.json"]
