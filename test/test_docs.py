"""The documentation stays true: every relative link resolves (file and heading), every command
and option the README and docs/ show exists, the README stays short with the two fresh-machine
commands first, and the generated parts are what tools/gen_docs.py makes."""
import re
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

import pytest

from apo_ros.cli.commands import COMMANDS
from apo_ros.io.gains import DETECTION_KEYS
from apo_ros.ros.params import OBSERVER_PARAMS, PLANT_PARAMS
from conftest import ROOT

DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)|!\[[^\]]*\]\(([^)\s]+)\)")
APO_ROS = str(Path(sys.executable).with_name("apo_ros"))


def _slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to '-'."""
    text = re.sub(r"[`*_]", "", heading.strip().lower())
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    out, fenced = set(), False
    for line in path.read_text().splitlines():
        if line.startswith("```"):
            fenced = not fenced
        elif not fenced and re.match(r"#{1,6} ", line):
            out.add(_slug(line.lstrip("#")))
    return out


def _links(path: Path):
    text = re.sub(r"```.*?```", "", path.read_text(), flags=re.S)
    for m in LINK.finditer(text):
        target = m.group(1) or m.group(2)
        if not re.match(r"[a-z]+:", target):  # http:, https:, mailto: are not ours to check here
            yield target


@pytest.mark.parametrize("doc", DOCS, ids=[p.name for p in DOCS])
def test_every_relative_link_resolves(doc):
    bad = []
    for target in _links(doc):
        file, _, anchor = target.partition("#")
        dest = (doc.parent / file).resolve() if file else doc
        if not dest.exists():
            bad.append(f"{target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
            bad.append(f"{target}: no heading #{anchor} in {dest.relative_to(ROOT)}")
    assert not bad, f"{doc.relative_to(ROOT)}: {bad}"


def test_readme_is_short_and_starts_with_the_two_commands():
    text = (ROOT / "README.md").read_text()
    assert len(text.encode()) < 12 * 1024, len(text.encode())
    commands = [line.strip() for line in text.splitlines() if line.startswith("    ") and line.strip()]
    assert commands[:2] == ["./tools/demo.sh", "./tools/test.sh"], commands[:2]
    assert (ROOT / ".ci" / "run").read_text().strip().endswith("./tools/test.sh")
    for doc in ("nodes.md", "formats.md", "estimator.md", "tuning.md", "reliability.md", "benchmarks.md"):
        assert f"docs/{doc}" in text, f"the README does not link docs/{doc}"


@lru_cache(maxsize=None)
def _help(command: str) -> str:
    r = subprocess.run([APO_ROS, command, "--help"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, (command, r.stderr[-500:])
    return r.stdout


def _documented_calls():
    """(doc, command, options, node parameters) for every `apo_ros <command> ...` shown as code
    (an indented block or `inline`)."""
    for doc in DOCS:
        text = doc.read_text()
        code = [ln for ln in text.splitlines() if ln.startswith("    ")] + re.findall(r"`([^`\n]+)`", text)
        for line in code:
            for m in re.finditer(r"apo_ros (?:<command>|([a-z_]+))((?: +[^ `|]+)*)", line):
                if m.group(1) is None or m.group(1) in ("ros2", "command"):
                    continue
                rest = m.group(2)
                ros = rest.partition("--ros-args")[2]
                opts = re.findall(r"(?<![\w-])(--[a-z][a-z-]*)", rest.partition("--ros-args")[0])
                params = re.findall(r"-p +([a-z_.]+):=", ros)
                yield doc.name, m.group(1), opts, params


def test_every_documented_command_and_option_exists():
    known = set(COMMANDS)
    node_params = {"observer": {q.name for q in OBSERVER_PARAMS} | set(DETECTION_KEYS),
                   "plant": {q.name for q in PLANT_PARAMS}}
    calls = list(_documented_calls())
    assert len(calls) >= 15, "the docs show fewer commands than expected: is the pattern still right?"
    bad = []
    for doc, cmd, opts, params in calls:
        if cmd not in known:
            bad.append(f"{doc}: apo_ros {cmd}: no such command")
            continue
        for opt in opts:
            if opt not in ("--help", "--ros-args") and not re.search(rf"(?<![\w-]){re.escape(opt)}(?![\w-])", _help(cmd)):
                bad.append(f"{doc}: apo_ros {cmd} {opt}: no such option")
        for p in params:
            if p not in node_params.get(cmd, {p}) and p != "use_sim_time":
                bad.append(f"{doc}: apo_ros {cmd} -p {p}: no such parameter")
    assert not bad, bad


def test_every_documented_script_exists():
    bad = []
    for doc in DOCS:
        for path in set(re.findall(r"(?<![\w/.])((?:tools|bench|examples|config|launch|test)/[\w./-]+\.(?:sh|py|yaml))",
                                   doc.read_text())):
            if not (ROOT / path).exists():
                bad.append(f"{doc.name}: {path}")
    assert not bad, bad


def test_generated_docs_are_up_to_date():
    r = subprocess.run([sys.executable, str(ROOT / "tools" / "gen_docs.py"), "--check"], capture_output=True,
                       text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stderr
