"""Rule parser, ``parse``, R2R files, parser scores, ``a2train parse`` and the parser benchmark.

The instructions below are written for these tests by the labelling guide's rules
(they are not R2R text); tests make their own files and never read shared data.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from a2data.errors import InputError
from a2train.cli import main
from a2train.vln import ACTIONS, SubTask, head_noun, parse
from a2train.vln.actionmap import ActionMapper, TfidfEmbedder
from a2train.vln.r2r import parse_file, read_r2r
from a2train.vln.rules import action_of_phrase, kind_of, parse_rules
from a2train.vln.scoring import read_labels, score

ROOT = Path(__file__).resolve().parents[1]

CASES = [
    ("Exit the bedroom, walk past the couch and stop at the fridge.",
     "exit bedroom|goPast couch|goTo fridge"),
    ("Walk out of the bathroom and turn right. Walk down the hall and stop at the top of the stairs.",
     "exit bathroom|goThrough hall|goTo top of the stairs"),
    ("Go straight through the kitchen and turn left. Walk past the dining table and wait near the big window.",
     "goThrough kitchen|goPast dining table|goTo big window"),
    ("Go up the stairs. At the top, turn right and walk into the bedroom on the left. Wait by the dresser.",
     "goThrough stairs|goInto bedroom|goTo dresser"),
    ("Walk around the pool table and go out the door to the deck. Stop by the grill.",
     "goPast pool table|exit door to the deck|goTo grill"),
    ("Turn around and walk towards the piano. Take a left at the piano and go up the three steps. "
     "Stop in the doorway to the kitchen.",
     "goTo piano|goThrough steps|goTo doorway to the kitchen"),
    ("Walk between the two chairs and continue into the hallway. Go to the end of the hallway and wait.",
     "goPast two chairs|goInto hallway|goTo end of the hallway"),
    ("Exit the room through the door on the right. Walk along the balcony and into the second bedroom. "
     "Stop at the foot of the bed.",
     "exit room|goThrough balcony|goInto second bedroom|goTo foot of the bed"),
    ("Walk through the living room past the tv and go into the kitchen. Stop when you get to the stove.",
     "goThrough living room|goPast tv|goInto kitchen|goTo stove"),
    ("Leave the pantry and kitchen, then walk between the sofa and the coffee table to the window.",
     "exit pantry|exit kitchen|goPast sofa|goPast coffee table|goTo window"),
    ("Climb down the ladder through the hatch and wait in the doorway.",
     "goThrough hatch|goThrough ladder|goTo doorway"),
    ("Walk passed the book case and into the den. Stop in between the lamp and the armchair.",
     "goPast bookcase|goInto den|goTo lamp and armchair"),
    ("Walk down one flight of stairs, go across the landing and wait in the room with piano.",
     "goThrough stairs|goThrough landing|goTo room with piano"),
    ("Head toward the window, then walk past it. You will be facing a mirror. Exit into the corridor.",
     "goPast window|goInto corridor"),
    ("Turn left and go straight. Turn around. Walk forward and stop.", ""),
]


def _pairs(spec: str) -> list[tuple[str, str]]:
    return [tuple(p.split(" ", 1)) for p in spec.split("|")] if spec else []


@pytest.mark.parametrize("text,expected", CASES)
def test_rules_follow_the_labelling_guide(text, expected):
    got = parse_rules(text)
    assert [(s.action, s.landmark) for s in got] == _pairs(expected)
    for s in got:    # the span is where the sub-task was said, and holds the landmark's head
        start, end = s.span
        assert 0 <= start < end <= len(text)
        said = text[start:end].lower()
        assert head_noun(s.landmark).split(" and ")[0][:4] in said.replace(" ", "") or said.endswith(" it")


def test_kinds_and_types():
    got = parse("Walk past the white couch and through the doorway into the kitchen.")
    assert [(s.action, s.landmark, s.kind) for s in got] == [
        ("goPast", "white couch", "object"), ("goThrough", "doorway", "region"), ("goInto", "kitchen", "region")]
    assert kind_of("top of the stairs") == "region" and kind_of("coffee table") == "object"
    assert all(isinstance(s, SubTask) for s in got)
    with pytest.raises(ValueError, match="action 'fly'"):
        SubTask("fly", "couch", "object")
    assert SubTask.from_dict(got[0].to_dict()) == got[0]
    with pytest.raises(InputError, match="kind 'thing'"):
        SubTask.from_dict({"action": "goTo", "landmark": "x", "kind": "thing", "span": [0, 1]})


def test_bad_instructions_give_empty_lists_or_clear_errors():
    assert parse("") == [] and parse("   \n ") == [] and parse("...!?") == []
    assert parse("Gehen Sie durch die Küche und dann in das Schlafzimmer bis zum Fenster.") == []
    assert parse("穿过厨房，然后走进卧室，在窗户旁边停下。") == []
    huge = " ".join(["walk past the couch and"] * 2000)   # 10 000 words
    with pytest.raises(InputError, match="10000 words; at most 1000"):
        parse(huge)
    assert len(parse_rules(huge)) >= 1                    # the rules themselves cope with it
    with pytest.raises(InputError, match="expected a string"):
        parse(None)


def test_head_nouns_and_lexicon():
    assert head_noun("the top of the stairs") == "top"
    assert head_noun("room with black couch") == "room"
    assert head_noun("two tables and post") == "tables and post"
    assert head_noun("") == ""
    assert action_of_phrase("walk past") == "goPast" and action_of_phrase("go_into") == "goInto"
    assert action_of_phrase("walk out of") == "exit" and action_of_phrase("until you reach") == "goTo"
    assert action_of_phrase("climb") == "goThrough" and action_of_phrase("sing") is None


def test_action_mapper_reports_each_mapping():
    mapper = ActionMapper()
    assert mapper.map("GoThrough").method == "exact"
    m = mapper.map("go_upstairs")
    assert (m.action, m.method) == ("goThrough", "tfidf") and 0 < m.score <= 1 and m.nearest
    assert mapper.map("go_upstairs") == m                     # deterministic
    emb = TfidfEmbedder(["walk past", "go into"])
    assert emb.embed(["walk past"]).shape == (1, len(emb.vocab))


def test_scores_match_in_order_on_action_and_head_noun():
    gold = [[("exit", "bedroom"), ("goPast", "white couch"), ("goTo", "fridge")]]
    assert score([[("exit", "the bedroom"), ("goPast", "couch"), ("goTo", "fridge")]], gold).f1 == 1.0
    swapped = score([[("goTo", "fridge"), ("exit", "bedroom")]], gold)
    assert swapped.matched == 1 and swapped.precision == 0.5 and swapped.recall == pytest.approx(1 / 3)
    wrong_action = score([[("exit", "bedroom"), ("goTo", "couch"), ("goTo", "fridge")]], gold)
    assert wrong_action.matched == 2 and wrong_action.landmark_matched == 3
    assert wrong_action.action_accuracy == pytest.approx(2 / 3) and wrong_action.exact_rate == 0.0
    assert wrong_action.confusion["goPast"]["goTo"] == 1 and wrong_action.confusion["exit"]["exit"] == 1
    assert "goThrough" in wrong_action.confusion_table()
    empty = score([[]], [[]])
    assert empty.exact_rate == 1.0 and empty.f1 == 0.0


def _r2r_file(path: Path, items) -> Path:
    path.write_text(json.dumps(items))
    return path


def test_parse_file_and_cli(tmp_path, capsys):
    src = _r2r_file(tmp_path / "r2r.json", [
        {"path_id": 7, "scan": "s1", "instructions": [CASES[0][0], CASES[2][0], ""]},
        {"path_id": 9, "instructions": [CASES[3][0]]},
        {"instruction_id": 3, "path_id": 11, "instruction": CASES[4][0]},        # RxR shape
    ])
    assert [(r.path_id, r.instruction_index) for r in read_r2r(src)] == [(7, 0), (7, 1), (7, 2), (9, 0), (11, 0)]
    out = tmp_path / "out" / "parsed.jsonl"
    assert main(["parse", "--r2r", str(src), "--out", str(out), "--no-progress"]) == 0
    assert "5 instructions" in capsys.readouterr().out
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(rows) == 5
    assert set(rows[0]) == {"path_id", "instruction_index", "instruction", "subtasks"}
    assert rows[0]["subtasks"][0] == {"action": "exit", "landmark": "bedroom", "kind": "region", "span": [0, 16]}
    assert rows[2]["subtasks"] == []
    assert [s["action"] for s in rows[3]["subtasks"]] == ["goThrough", "goInto", "goTo"]
    assert all(s["action"] in ACTIONS for r in rows for s in r["subtasks"])

    # one bad instruction is recorded, the rest are written; exit code 1 (into a new file: a run with
    # failures does not replace a good one, test_a_run_with_failures_does_not_replace_a_good_output)
    long = _r2r_file(tmp_path / "long.json", [{"path_id": 1, "instructions": ["go " * 50, CASES[1][0]]}])
    out = out.with_name("long.jsonl")
    assert main(["parse", "--r2r", str(long), "--out", str(out), "--max-words", "20", "--no-progress"]) == 1
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert "at most 20" in rows[0]["error"] and rows[1]["subtasks"]

    assert main(["parse", CASES[0][0]]) == 0
    assert "1. exit      bedroom  (region) [0:16]" in capsys.readouterr().out
    assert main(["parse", "--json", "Turn left."]) == 0
    assert json.loads(capsys.readouterr().out) == []


@pytest.mark.parametrize("content,message", [
    ("[{\"path_id\": 1, \"instructions\": [\"go\"]", "not valid JSON: .* line 1 column"),
    ("{\"path_id\": 1}", "expected a JSON list of R2R items"),
    ("[{\"instructions\": [\"go\"]}, 3, {\"path_id\": 2, \"instructions\": \"go\"}]",
     "item 0: missing path_id.*item 1: expected an object.*item 2 \\(path_id 2\\): 'instructions' must be a list"),
])
def test_files_not_in_r2r_format(tmp_path, capsys, content, message):
    src = tmp_path / "bad.json"
    src.write_text(content)
    out = tmp_path / "parsed.jsonl"
    with pytest.raises(InputError, match=message):
        parse_file(src, out, parser=None, max_words=100)
    assert main(["parse", "--r2r", str(src), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("a2train parse: error: ") and str(src) in err and "Traceback" not in err
    assert not out.exists()


def test_cli_usage_errors(tmp_path, capsys):
    assert main(["parse"]) == 2
    assert "give one instruction or --r2r" in capsys.readouterr().err
    assert main(["parse", "--r2r", str(tmp_path / "missing.json"), "--out", str(tmp_path / "o.jsonl")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["parse", " ".join(["go"] * 1001)]) == 2
    assert "1001 words" in capsys.readouterr().err


def test_parse_does_not_import_torch():
    code = ("import sys; from a2train.cli import main; "
            "assert main(['parse', 'Walk past the couch.']) == 0; "
            "assert 'torch' not in sys.modules, 'torch imported'")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert "goPast" in done.stdout


def test_benchmark_scores_a_labels_file(tmp_path):
    labels = tmp_path / "labels.jsonl"
    rows = [{"path_id": k, "instruction": text, "subtasks": [list(p) for p in _pairs(spec)]}
            for k, (text, spec) in enumerate(CASES[:6])]
    rows[5]["subtasks"] = [["goPast", "piano"]]        # one label the rules do not give
    labels.write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    done = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "parser.py"), "--labels", str(labels),
                           "--dev-lines", "4", "--speed-seconds", "0"], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    lines = {line.split()[0]: line.split() for line in done.stdout.splitlines() if line.split()[:1] in
             (["dev"], ["heldout"], ["all"])}
    assert lines["dev"][1:5] == ["4", "12", "12", "12"] and lines["dev"][7] == "1.000"
    assert lines["heldout"][1] == "2" and float(lines["heldout"][7]) < 1.0
    assert read_labels(labels)[5].subtasks == [("goPast", "piano")]
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"instruction": "go", "subtasks": [["fly", "x"]]}\nnot json\n')
    with pytest.raises(InputError, match="line 1: 'subtasks'.*line 2: not JSON"):
        read_labels(bad)


def test_random_word_salad_never_breaks_the_rules():
    """Any sequence of lexicon words parses without an exception, into valid sub-tasks inside the text."""
    import random

    from a2train.vln import lexicon as L

    vocab = sorted(set(L.VERBS) | {w for k in L.TRIGGERS for w in k} | L.DETERMINERS | L.ROOMS | L.PASSAGES
                   | L.STAIRS | L.ADVERBS | L.CONJUNCTIONS | L.BE | L.PART_WORDS | L.NUMBERS
                   | {".", ",", ";", "!", "couch", "it", "that", "Ü", "日本", "'"})
    rng = random.Random(12)
    found = 0
    for _ in range(1500):
        text = " ".join(rng.choice(vocab) for _ in range(rng.randint(0, 25)))
        for s in parse_rules(text):
            assert s.action in ACTIONS and s.landmark.strip() and 0 <= s.span[0] <= s.span[1] <= len(text)
            found += 1
    assert found > 100


def test_the_sample_r2r_file_parses(tmp_path, capsys):
    """examples/r2r_sample.json is in R2R's format and gives sub-tasks of every kind the README names."""
    sample = Path(__file__).resolve().parents[1] / "examples" / "r2r_sample.json"
    out = tmp_path / "parsed.jsonl"
    assert main(["parse", "--r2r", str(sample), "--out", str(out), "--no-progress"]) == 0
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert [(r["path_id"], r["instruction_index"]) for r in rows] == [(p, i) for p in (1, 2, 3) for i in range(3)]
    assert [(s["action"], s["landmark"]) for s in rows[0]["subtasks"]] == [
        ("exit", "bedroom"), ("goPast", "couch"), ("goTo", "fridge")]
    assert rows[-1]["subtasks"] == [] and "error" not in rows[-1]
    assert {s["action"] for r in rows for s in r["subtasks"]} == set(ACTIONS)


def test_a_run_with_failures_does_not_replace_a_good_output(tmp_path, capsys):
    sample = Path(__file__).resolve().parents[1] / "examples" / "r2r_sample.json"
    out = tmp_path / "parsed.jsonl"
    assert main(["parse", "--r2r", str(sample), "--out", str(out), "--no-progress"]) == 0
    good = out.read_text()
    capsys.readouterr()
    assert main(["parse", "--r2r", str(sample), "--out", str(out), "--no-progress", "--max-words", "8"]) == 1
    printed = capsys.readouterr().out
    failed = tmp_path / "parsed.jsonl.failed"
    assert out.read_text() == good and f"in {failed};" in printed and f"{out} kept as it was" in printed
    assert any("error" in json.loads(line) for line in failed.read_text().splitlines())
    # an output that already holds failures is replaced as before
    assert main(["parse", "--r2r", str(sample), "--out", str(failed), "--no-progress", "--max-words", "8"]) == 1
    assert not (tmp_path / "parsed.jsonl.failed.failed").exists()
