"""Regenerate every generated piece of the documentation from the code and the measurements:

* config/observer_node.yaml        from apo_ros/ros/params.py (the node parameter table)
* the parameter tables in docs/nodes.md (between the `<!-- generated: ... -->` markers)
* docs/reliability.md              from test/catalogue.py (every bad input the suite tests)
* docs/benchmarks.md               from bench/results/*.md (what each benchmark measured)
* docs/fleet.md                    the batch table's columns and the montecarlo spec defaults

    .venv/bin/python tools/gen_docs.py            # write
    .venv/bin/python tools/gen_docs.py --check    # exit 1 and name what is out of date

test/test_docs.py runs the check: the generated text in the repository is what this makes.
"""
from __future__ import annotations

import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))

BENCHMARKS = [  # (result name, title, what it measures and against what)
    ("latency", "Live latency", "y published -> f_hat received at 1 kHz, the observer against a bare relay node "
     "(same subscriptions, one message per completed sample, no math) in the same run: `bench/latency.py`"),
    ("latency_view", "Live latency with the view", "the same, without `apo_ros view` and with it (and the official "
     "Foxglove client subscribed to every channel), once per `--sched`, alternating in one run: "
     "`bench/latency.py --view`"),
    ("max_rate", "Maximum rate", "the highest sample rate with zero dropped samples over 30 s, per executor: "
     "`bench/max_rate.py`"),
    ("offline_throughput", "Offline throughput", "the batch core against the per-sample core over the reference "
     "bag, and the whole `offline` command: `bench/offline_throughput.py`"),
    ("design_scaling", "Design scaling", "one LMI solve (checks, T1/T2/S, LMI, verification) on random models, "
     "n x h grid, Clarabel against SCS and the formulations: `bench/design_scaling.py`"),
    ("design_limits", "Design cost by model size", "the whole `design` workflow (default tuning) on random "
     "models against the upper estimate the size limits print (`apo_ros.core.limits`): `bench/design_limits.py`"),
    ("flood", "Unpaired flood", "10 kHz of u whose stamps y and theta never have, the plant at 1 kHz: the share of "
     "its samples estimated, the observer against the pairing-only relay in the same run: `bench/flood.py`"),
    ("pairing_window", "The pairing window's cost", "the observer's pipeline in one process under a 10 kHz "
     "unpaired flood on u, per `pairing.max_pending` (64, 1024, 4096, 16384), alternating in one run: "
     "`bench/pairing_window.py`"),
    ("burst_depth", "Middleware queue depth", "`qos.depth` on the observer, the plant and a listener (1000, "
     "16384), the writers' heartbeat (100 ms as shipped, Fast DDS's 3 s) and the pairing window, "
     "alternating: samples lost to a burst of 300 8 MB messages on u at 1 kHz, and how soon an observer "
     "SIGKILLed and started again estimates: `bench/burst_depth.py`"),
    ("burst_memory", "Memory under a burst of large messages", "300 messages of 8 MB on u, the plant at 1 kHz: the "
     "observer's RSS (peak, 5 s after), the longest wait between two estimates and the share estimated, per Fast "
     "DDS reader setting (the shipped DYNAMIC memory, a reader-side max_samples, rmw's grown buffers) and without "
     "the burst (the CPU's own bound), alternating in one run: `bench/burst_memory.py`"),
    ("burst_memory_alloc", "Memory under a burst: the allocator", "the same burst, the shipped observer (glibc's "
     "mmap threshold fixed at 1 MiB) against glibc's own threshold, with and without malloc_trim every 0.5 s: "
     "`bench/burst_memory.py --variants shipped heap trim`"),
    ("any_plant", "The default tuning on other plants", "10 seeded random plants (3 inputs, 2 fault channels), "
     "the acceptance scenario, the old default in the same run: `bench/any_plant.py`"),
    ("spec_front", "The default and a specification on the trade-off front", "the default design and a "
     "specification's (`--track-band` the default's slowest band, `--detect` twice its largest detectable size) "
     "against a sweep of `--bandwidth` x `--proportional` (each point what `design` gives for them) and the other "
     "structure, the classic LMI at the same bandwidths, on the shipped models, the random "
     "n = 6 plant of docs/tuning.md and the ten random plants of bench/any_plant.py: `bench/spec_front.py`"),
    ("spec_check", "Designs from a specification, checked by simulation", "`design --track-band --detect` on the "
     "random n = 6 plant checked with `simulate`, and `montecarlo --check` over 10 fault-free hours of it and of "
     "the shipped circuit gains (issue 25 acceptance 1-3): `bench/spec_check.py`"),
    ("spec_design_time", "The cost of a specification", "the whole `design` command on the circuit with "
     "`--track-band 1.5 --detect 0.5`, today's default and the default before issue 25, alternating in one run: "
     "`bench/spec_design_time.py`"),
    ("tradeoff", "Estimation trade-off", "f1 RMSE against fault-free noise on the circuit, APO and PIPO over their "
     "knobs: `bench/tradeoff.py`"),
    ("soak", "Soak", "10 minutes at 1 kHz: drops and memory: `bench/soak.py`"),
    ("long_bags", "Bags of any length", "`offline`, `report`, `recover` and `play` on 10- and 60-minute 1 kHz "
     "recordings, each a process (wall time, peak RSS), against a raw read of the same bag: `bench/long_bags.py`"),
    ("readers", "MCAP readers", "why the bag layer keeps a reader of its own: every message of the 10-minute bag "
     "read raw by apo_ros.io.chunks, the `mcap` package's readers, rosbags and a Rust-backed reader "
     "(roboto-mcap-codec), indexed and as a crashed recording left it, each a process: `bench/readers.py`"),
    ("offline_equality", "Offline against the message-by-message path", "f_hat of `offline` on the 10-minute "
     "bag against the same bag decoded by rosbags and fed one message at a time to the live node's pipeline: "
     "`bench/offline_equality.py`"),
    ("batch", "Fleet batch", "`apo_ros batch` over 20 bags, 1 against 2 workers, Ray and plain processes, and the "
     "engines' start-up cost: `bench/batch.py`"),
    ("sources", "Sources files", "the observer's CPU per sample at 1 kHz fed a rig's own topics through a sources "
     "file against the same run as the JointState contract, alternating in one run, and `offline --sources` over "
     "a 10-minute rig bag against `offline` over the contract bag: `bench/sources.py`"),
    ("montecarlo", "Monte-Carlo", "`apo_ros montecarlo` runs of 40 s at 1 kHz with 1 and 2 workers, and the vectorised "
     "plant against the per-sample one: `bench/montecarlo.py`"),
]


def observer_node_yaml() -> str:
    from apo_ros.ros.params import observer_node_yaml as make

    return make()


def nodes_md(current: str) -> str:
    from apo_ros.ros.params import nodes_markdown_table

    def fill(text: str, node: str) -> str:
        pat = re.compile(rf"(<!-- generated: {node} parameters \(python tools/gen_docs.py\) -->\n).*?(<!-- end generated -->)",
                         re.S)
        if not pat.search(text):
            raise SystemExit(f"docs/nodes.md: no generated block for {node}")
        return pat.sub(lambda m: m.group(1) + nodes_markdown_table(node) + "\n" + m.group(2), text)

    return fill(fill(current, "observer"), "plant")


def fleet_md(current: str) -> str:
    """docs/fleet.md's generated blocks: the batch table's columns and the spec file's defaults."""
    import yaml

    from apo_ros.jobs.batch import COLUMNS
    from apo_ros.jobs.montecarlo import DEFAULT_SPEC

    blocks = {
        "batch columns": "| column | type | meaning |\n| --- | --- | --- |\n"
                         + "\n".join(f"| `{n}` | {t.rstrip('_')} | {m} |" for n, t, m in COLUMNS),
        "spec defaults": "```yaml\n" + yaml.safe_dump(DEFAULT_SPEC, sort_keys=False, default_flow_style=None).strip()
                         + "\n```",
    }
    for name, body in blocks.items():
        pat = re.compile(rf"(<!-- generated: {name} \(python tools/gen_docs.py\) -->\n).*?(<!-- end generated -->)", re.S)
        if not pat.search(current):
            raise SystemExit(f"docs/fleet.md: no generated block for {name}")
        current = pat.sub(lambda m: m.group(1) + body + "\n" + m.group(2), current)
    return current


def reliability_md() -> str:
    from catalogue import CASES, markdown

    areas = sorted({c.area for c in CASES})
    return "\n".join([
        "# Reliability catalogue",
        "",
        "<!-- generated from test/catalogue.py by tools/gen_docs.py: do not edit -->",
        "",
        "Every bad input below is a test case (`test/catalogue.py`, run by `test/test_reliability.py`): it is fed to",
        "the part of apo_ros that meets it in use (the design workflow, the gains loader, the observer's message",
        "pipeline, the bag reader) and must come out as the project's own error naming the field, parameter or",
        "file, or as a counted, reported event while the component keeps estimating - never a crash - and nothing",
        "already written may change (a good gains file next to a bad model, an existing recording).",
        "",
        f"{len(CASES)} cases in the areas {', '.join(areas)}.",
        "",
        markdown(),
        "",
        "Also in the suite: the observer SIGKILLed and restarted mid-run is back within tolerance within 2 s",
        "(`test_live.py`); a SIGKILLed recorder loses at most 0.1 % of what it received (`test_record.py`); only",
        "safe YAML loaders are used; hypothesis fuzzes the model loader, the gains parameters and text, the CDR",
        "decoder and the bag reader; SIGINT and SIGTERM end every node cleanly, 20 times each (`test_operate.py`).",
        "",
    ])


def benchmarks_md() -> str:
    out = ["# Benchmarks", "",
           "<!-- generated from bench/results/ by tools/gen_docs.py: do not edit -->", "",
           "One command each (the ROS ones through `tools/netns.sh --private`), each against a baseline measured in",
           "the same run; `bench/run_all.sh` runs them all. Not part of the test suite: speed and memory targets live",
           "here, as ratios measured side by side. Machine: the one the results name (2 cores here).", ""]
    for name, title, what in BENCHMARKS:
        md = ROOT / "bench" / "results" / f"{name}.md"
        js = ROOT / "bench" / "results" / f"{name}.json"
        out += [f"## {title}", "", what + ".", ""]
        if not md.exists():
            out += ["(not measured yet)", ""]
            continue
        when = ""
        if js.exists():
            try:
                when = json.loads(js.read_text()).get("date", "")
            except ValueError:
                when = ""
        body = re.sub(r"\]\((?![a-z]+:|/|#)([^)]+)\)", r"](../bench/results/\1)", md.read_text().strip())
        out += [body, ""]
        if when:
            out += [f"Measured {when}.", ""]
        png = md.with_suffix(".png")
        if png.exists() and png.name not in body:
            out += [f"![{title}](../bench/results/{png.name})", ""]
    return "\n".join(out)


def targets() -> dict[Path, str]:
    nodes = ROOT / "docs" / "nodes.md"
    return {
        ROOT / "config" / "observer_node.yaml": observer_node_yaml(),
        nodes: nodes_md(nodes.read_text()),
        ROOT / "docs" / "reliability.md": reliability_md(),
        ROOT / "docs" / "benchmarks.md": benchmarks_md(),
        ROOT / "docs" / "fleet.md": fleet_md((ROOT / "docs" / "fleet.md").read_text()),
    }


def main() -> int:
    check = "--check" in sys.argv
    stale = []
    for path, text in targets().items():
        if not path.exists() or path.read_text() != text:
            stale.append(path.relative_to(ROOT))
            if not check:
                path.write_text(text)
    if check and stale:
        print("out of date (run: .venv/bin/python tools/gen_docs.py): " + ", ".join(map(str, stale)), file=sys.stderr)
        return 1
    if not check:
        print("wrote " + (", ".join(map(str, stale)) if stale else "nothing (all up to date)"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
