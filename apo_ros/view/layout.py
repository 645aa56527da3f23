"""The Foxglove layout that shows the observer, made with the Foxglove SDK's layouts module (no ROS).

Per namespace one tab; in it, per fault channel j a plot of f̂_j against the true f_j with the
evaluator's ε_j and the threshold band ±threshold_j (fault_state), and the fault state (flag_j)
below it; a residual plot (r1..rm); a state plot (x against x̂); the Diagnostics panels.

    python -m apo_ros.view.layout --write          # regenerate config/foxglove/ (a test checks it)
    python -m apo_ros.view.layout --gains my.yaml --namespace /plant1 -o my_layout.json

Two files from the one layout: ``apo_ros.json``, the layout document Foxglove's and Lichtblick's
"Import from file..." read (configById + a mosaic tree), and ``apo_ros.sdk.json``, the SDK's own
layout JSON (``Layout.to_json``). The topic and field names come from the topic contract
(apo_ros.ros.messages: JointState position[] = values; fault_state position[] = ε, velocity[] =
thresholds, effort[] = flags) and the labels from the gains (apo_ros.core.pipeline.output_labels).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import foxglove.layouts as fl

from ..core.pipeline import FAULT_STATE, output_labels, status_name
from ..io.gains import load_gains
from ..io.paths import SOURCE_ROOT, config_file

SHIPPED_NAMESPACES = ("/apo", "/circuit")  # the demo's (tools/demo.sh) and the reference bag's
OUT_DIR = SOURCE_ROOT / "config" / "foxglove"
TRUE, ESTIMATE, EPS, BAND = "#9e9e9e", "#1f77b4", "#ff7f0e", "#d62728"
# panel types whose name in the SDK's layout API differs from the one exported layouts use
CLASSIC_PANEL_TYPES = {"DiagnosticsSummary": "DiagnosticSummary", "DiagnosticsDetail": "DiagnosticStatusPanel"}


def _series(path: str, label: str, color: str, style: str = "solid", size: float = 1.5) -> fl.PlotSeries:
    return fl.PlotSeries(value=path, label=label, color=color, line_style=style, line_size=size, enabled=True,
                         timestamp_method="receiveTime")


def _plot(title: str, series: list[fl.PlotSeries], y_label: str) -> fl.PlotPanel:
    return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=series, is_synced=True, x_axis_val="timestamp",
                                                          show_legend=True, legend_display="floating",
                                                          y_axis_label=y_label))


def _split(direction: str, items: list[tuple[float, object]]) -> fl.SplitContainer:
    return fl.SplitContainer(direction=direction, items=[fl.SplitItem(proportion=p, content=c) for p, c in items])


def namespace_view(ns: str, labels: dict[str, list[str]], hardware_id: str) -> fl.SplitContainer:
    """The panels of one observer namespace.

    Parameters
    ----------
    ns : str
        The namespace, e.g. /apo (topics /apo/f_hat, ...).
    labels : dict
        ``faults``, ``states`` and ``residual`` labels (name[] of f and f_hat, x and x_hat, residual).
    hardware_id : str
        The observer's DiagnosticStatus hardware_id (the model's name).
    """
    ns = ns.rstrip("/")
    rows: list[tuple[float, object]] = []
    for j, lab in enumerate(labels["faults"]):
        plot = _plot(f"fault {lab}: f̂ against f, threshold band", [
            _series(f"{ns}/f.position[{j}]", f"f {lab} (true)", TRUE, "dashed"),
            _series(f"{ns}/f_hat.position[{j}]", f"f̂ {lab}", ESTIMATE, size=2.0),
            _series(f"{ns}/{FAULT_STATE}.position[{j}]", f"ε {lab} (filtered f̂)", EPS, size=1.0),
            _series(f"{ns}/{FAULT_STATE}.velocity[{j}]", "+threshold", BAND, "dotted"),
            _series(f"{ns}/{FAULT_STATE}.velocity[{j}].@negative", "−threshold", BAND, "dotted"),
        ], "fault [input units]")
        state = fl.StateTransitionsPanel(title=f"fault state {lab}", config=fl.StateTransitionsConfig(
            is_synced=True, show_legend=True, paths=[fl.StateTransitionsSeries(
                value=f"{ns}/{FAULT_STATE}.effort[{j}]", label=f"{lab} flag", timestamp_method="receiveTime",
                custom_states=fl.StateTransitionsRangeCustomStates(
                    states=[fl.StateTransitionsRangeCustomState(value=0.5, operator=">=", label="FAULT", color=BAND)],
                    otherwise=fl.StateTransitionsBaseCustomState(label="no fault", color="#2ca02c")))]))
        rows += [(3.0, plot), (1.0, state)]
    residual = _plot("residual r = S (y - C x̂)", [
        _series(f"{ns}/residual.position[{i}]", lab, c)
        for i, (lab, c) in enumerate(zip(labels["residual"], _colors(len(labels["residual"]))))], "residual")
    states = _plot("state: x (dashed) against x̂", [
        s for i, (lab, c) in enumerate(zip(labels["states"], _colors(len(labels["states"]))))
        for s in (_series(f"{ns}/x.position[{i}]", f"{lab} (true)", c, "dashed"),
                  _series(f"{ns}/x_hat.position[{i}]", f"{lab} estimate", c))], "state")
    rows.append((3.0, _split("row", [(1.0, residual), (1.0, states)])))
    diagnostics = _split("column", [
        (1.0, fl.DiagnosticsSummaryPanel(title="diagnostics", config=fl.DiagnosticsSummaryConfig(
            topic_to_render="/diagnostics", sort_by_level=False))),
        (2.0, fl.DiagnosticsDetailPanel(title=f"observer {ns or '/'}", config=fl.DiagnosticsDetailConfig(
            topic_to_render="/diagnostics", selected_hardware_id=hardware_id, selected_name=status_name(ns)))),
    ])
    return _split("row", [(3.0, _split("column", rows)), (1.0, diagnostics)])


def _colors(n: int) -> list[str]:
    palette = ["#1f77b4", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f"]
    return [palette[i % len(palette)] for i in range(n)]


def make_layout(gains: str | Path, namespaces=SHIPPED_NAMESPACES) -> fl.Layout:
    """The layout for an observer with these gains, one tab per namespace."""
    gf = load_gains(gains)
    out = output_labels(gf.gains)
    labels = {"faults": out["f_hat"], "states": out["x_hat"], "residual": out["residual"]}
    hardware_id = gf.model.name or str(gf.provenance.get("model_name", "plant"))
    tabs = [fl.TabItem(title=ns, content=namespace_view(ns, labels, hardware_id)) for ns in namespaces]
    return fl.Layout(content=fl.TabContainer(tabs=tabs, selected_tab_index=0) if len(tabs) > 1 else tabs[0].content)


def classic_document(layout: fl.Layout) -> dict:
    """The layout as the document Foxglove and Lichtblick export and import: ``configById``
    (panel id -> config) and ``layout`` (a mosaic: a panel id or {direction, first, second,
    splitPercentage}); tabs become a Tab panel whose tabs hold their own mosaic."""
    sdk = json.loads(layout.to_json())
    configs: dict[str, dict] = {}

    def mosaic(node: dict):
        kind = node["type"]
        if kind == "panel":
            panel_type = CLASSIC_PANEL_TYPES.get(node["panelType"], node["panelType"])
            pid = f"{panel_type}!apo{len(configs) + 1}"
            config = dict(node.get("config") or {})
            if node.get("title"):
                config["foxglovePanelTitle"] = node["title"]
            configs[pid] = config
            return pid
        if kind == "split":
            items = node["items"]
            if len(items) == 1:
                return mosaic(items[0]["content"])
            total = sum(i["proportion"] for i in items)
            first = mosaic(items[0]["content"])
            rest = mosaic({"type": "split", "direction": node["direction"], "items": items[1:]})
            return {"direction": node["direction"], "first": first, "second": rest,
                    "splitPercentage": round(100.0 * items[0]["proportion"] / total, 3)}
        if kind == "tabs":
            pid = f"Tab!apo{len(configs) + 1}"
            configs[pid] = {}  # reserve the id before the tabs' panels take theirs
            configs[pid] = {"activeTabIdx": node.get("selectedTabIndex", 0),
                            "tabs": [{"title": t["title"], "layout": mosaic(t["content"])} for t in node["tabs"]]}
            return pid
        raise ValueError(f"no classic form for a {kind!r} container")  # stacks are not used here

    root = mosaic(sdk["content"])
    return {"configById": configs, "globalVariables": sdk.get("variables") or {}, "userNodes": {},
            "playbackConfig": {"speed": 1.0}, "layout": root}


def layout_files(gains: str | Path, namespaces=SHIPPED_NAMESPACES) -> dict[str, str]:
    """{file name: text} of the two layout files (see the module docstring)."""
    layout = make_layout(gains, namespaces)
    return {"apo_ros.json": json.dumps(classic_document(layout), indent=2, ensure_ascii=False) + "\n",
            "apo_ros.sdk.json": json.dumps(json.loads(layout.to_json()), indent=2, ensure_ascii=False) + "\n"}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m apo_ros.view.layout", description=__doc__.split("\n\n")[0])
    ap.add_argument("--gains", default=str(config_file("circuit_apo.yaml")), help="the observer's gains (labels)")
    ap.add_argument("--namespace", nargs="+", default=list(SHIPPED_NAMESPACES), help="one tab per namespace")
    ap.add_argument("-o", "--output", help="write the importable layout here (default: print it)")
    ap.add_argument("--write", action="store_true", help="regenerate the shipped files in config/foxglove/")
    a = ap.parse_args(argv)
    files = layout_files(a.gains, a.namespace)
    if a.write:
        OUT_DIR.mkdir(parents=True, exist_ok=True)
        for name, text in files.items():
            (OUT_DIR / name).write_text(text)
            print(OUT_DIR / name)
    elif a.output:
        Path(a.output).write_text(files["apo_ros.json"])
    else:
        print(files["apo_ros.json"], end="")
    return 0


if __name__ == "__main__":
    from ..process import run_main

    raise SystemExit(run_main(main))
