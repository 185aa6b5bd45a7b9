"""Alarm rules are components: the shipped rules as classes, a user's rule from outside the package selected on the
command line (the example of docs/architecture.md, run as written), its parameters checked by the schema."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tea.core.errors import ConfigError
from tea.method.alarm import AlarmInput, Bidirectional, make_rule, rule_parameters

ROOT = Path(__file__).resolve().parents[2]


def doc_example() -> str:
    text = (ROOT / "docs" / "architecture.md").read_text()
    section = text[text.index("**An alarm rule.**"):]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def write_example(folder: Path) -> Path:
    (folder / "myrules.py").write_text(doc_example())
    return folder


def test_the_documented_example_is_ten_lines_and_a_rule():
    code = doc_example()
    assert len(code.strip().splitlines()) <= 10
    ns: dict = {}
    exec(compile(code, "myrules.py", "exec"), ns)
    rule = make_rule(ns["cautious"], {"tau_plus": 0.5, "tau_minus": 0.1, "min_free": 0.9})  # thresholds: not declared
    assert rule(AlarmInput("[FORWARD]", 0.85, 0.0)) and not rule(AlarmInput("[FORWARD]", 0.95, 0.0))
    assert not rule(AlarmInput("[STOP]", 0.0, 1.0))
    assert [n for n, _ in rule_parameters(ns["cautious"])] == ["min_free"]


def test_shipped_rules_take_the_thresholds_they_declare():
    assert make_rule(Bidirectional, {"tau_plus": 0.3, "tau_minus": 0.2}) == Bidirectional(0.3, 0.2)
    with pytest.raises(TypeError):
        make_rule(Bidirectional, {"margin": 1})


def test_a_user_rule_parameters_are_checked(tmp_path, monkeypatch):
    from tea.runtime import config as cs
    from tests.runtime.test_config import quick_cfg

    monkeypatch.syspath_prepend(str(write_example(tmp_path)))
    cs.node_model.cache_clear()
    try:
        ok = quick_cfg("alarm._target_=myrules.cautious", "+alarm.min_free=0.9")
        assert cs.problems(ok) == []
        errs = cs.problems(quick_cfg("alarm._target_=myrules.cautious", "+alarm.min_free=fast"))
        assert [e.key for e in errs] == ["alarm.min_free"]
        errs = cs.problems(quick_cfg("alarm._target_=myrules.cautious", "+alarm.margin=1"))
        assert [e.key for e in errs] == ["alarm.margin"]
        errs = cs.problems(quick_cfg("alarm.tau_plus=1.5"))
        assert [e.key for e in errs] == ["alarm.tau_plus"] and isinstance(errs[0], ConfigError)
    finally:
        cs.node_model.cache_clear()
        sys.modules.pop("myrules", None)


def _steps(run: Path) -> list[dict]:
    out = []
    for f in sorted(run.glob("*/steps.jsonl")):
        out += [json.loads(line) for line in f.read_text().splitlines() if line.strip()]
    return out


@pytest.mark.slow
def test_a_user_rule_on_the_command_line_decides_the_alarms_of_the_default_run(synth_split, tmp_path):
    (tmp_path / "rules").mkdir()
    write_example(tmp_path / "rules")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(tmp_path / "rules")]),
           "TEA_CACHE": str(tmp_path / "cache")}
    env.pop("HYDRA_FULL_ERROR", None)

    def run(*args):
        p = subprocess.run([sys.executable, str(ROOT / "run.py"), "dataset=a2a", f"dataset.root={synth_split}",
                            "progress=false", *args], cwd=tmp_path, env=env, capture_output=True, text=True,
                           timeout=600)
        assert p.returncode == 0, p.stderr[-2000:]
        return _steps(tmp_path / "results" / args[0].split("=", 1)[1])

    # min_free above 1: every decided [FORWARD] alarms, where the paper's rule alarms only on S- > tau_-
    steps = run("name=mine", "dataset.limit=1", "alarm._target_=myrules.cautious", "+alarm.min_free=1.01")
    tea_steps = [s for s in steps if s.get("alarm") is not None]
    assert tea_steps
    for s in tea_steps:  # every TEA step's alarm is the user's rule on that step's decided action and S+
        assert s["alarm"] == (s["decision"]["action"] == "[FORWARD]" and s["s_plus"] < 1.01), s["tick"]
    paper = Bidirectional()
    changed = [s for s in tea_steps if s["alarm"] != paper(AlarmInput(s["decision"]["action"], s["s_plus"],
                                                                     s["s_minus"]))]
    assert changed and all(s["rethink"] is not None for s in changed if s["alarm"])
