"""The benchmark report as Markdown: the tables of ``benchmarks/RESULTS.md``, from one run's JSON.

``oslecs bench`` writes it beside the JSON (``pipeline.md``); ``python -m benchmarks.report
FILE.json`` prints it again from a saved report.
"""

from __future__ import annotations

import json
import sys

from systems.schedule import FRAME

_STAGES = tuple((s.name, s.label) for s in FRAME)


def _f(v, digits=3):
    return "" if v is None else f"{v:.{digits}f}"


def _table(head, rows) -> list:
    out = ["| " + " | ".join(head) + " |", "|" + "|".join("---:" for _ in head) + "|"]
    out += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return out


def _workload(w) -> list:
    head = (["N"] + [short for _, short in _STAGES]
            + ["total ms", "us/char", "skin Mvert/s", "skin / fill", "skin / NT fill", "before total ms",
               "before skin ms", "speedup (total, skin)", "naive us/char (x)"])
    rows = []
    for r in w["results"]:
        st = r["stages_ms"]
        b = r.get("before")
        vps = r.get("vertices_per_second")
        nv = r.get("naive")
        rows.append([r["n"]] + [_f(st.get(k)) for k, _ in _STAGES]
                    + [_f(r["total_ms"], 2), _f(r["per_character_us"], 1), f"{vps / 1e6:.0f}" if vps else "",
                       _f(r.get("skin_fraction_of_fill_bandwidth"), 2),
                       _f(r.get("skin_fraction_of_streaming_fill_bandwidth"), 2),
                       _f(b["total_ms"], 2) if b else "", _f(b["stages_ms"]["skin_meshes"], 2) if b else "",
                       f"{r['speedup']:.2f}, {r['skin_speedup']:.2f}" if b and r.get("speedup") else "",
                       f"{nv['per_character_us']:.0f} ({nv['ratio']:.0f}x)" if nv and nv.get("ratio") else ""])
    steal = w.get("cpu_steal_fraction")
    note = [] if steal is None else [f"CPU time stolen by the hypervisor while this workload ran: {100 * steal:.0f}%",
                                     ""]
    return [f"### {w['name']}: {w['description']}", ""] + note + _table(head, rows) + [""]


def _mixed(report) -> list:
    rows = []
    for w in report["workloads"]:
        for r in w["results"]:
            if "mixed_over_alone" in r:
                alone = ", ".join(f"{k} {v:.2f}" for k, v in r["alone_total_ms"].items())
                rows.append([r["n"], _f(r["total_ms"], 2), _f(r["alone_sum_ms"], 2), alone,
                             _f(r["mixed_over_alone"], 3)])
    if not rows:
        return []
    return (["### mixed crowd against the same counts of each model, one model per world", ""]
            + _table(["N", "one world ms", "one model per world, sum ms", "each ms", "ratio"], rows) + [""])


def _with(report, key):
    """``(workload, result, result[key])`` for every result of the report that has ``key``."""
    return [(w, r, r[key]) for w in report["workloads"] for r in w["results"] if r.get(key)]


def _reduced(report) -> list:
    rows = []
    for w, r, red in _with(report, "reduced_rate"):
        cells = [w["name"], r["n"], _f(r["total_ms"], 2)]
        for label in ("reduced", "reduced_walking"):
            x = red[label]
            cells += [_f(x["total_ms"], 2), _f(x["over_full_rate"], 2)]
        cells.append(_f(red["reduced_walking"]["stages_ms"].get("move_held_poses"), 3))
        rows.append(cells)
    if not rows:
        return []
    return ([("### reduced update rates (a quarter of each crowd posed every frame, a quarter every 2nd, half "
              "every 4th: half the posing work)"), ""]
            + _table(["workload", "N", "full rate ms", "reduced ms", "x full", "reduced, walking ms", "x full",
                      "moving held poses ms"], rows) + [""])


def _shared(report) -> list:
    found = _with(report, "pose_sharing")
    rows = []
    for w, r, sh in found:
        st = sh["stages_ms"]
        rows.append([w["name"], r["n"], _f(r["total_ms"], 2), _f(sh["total_ms"], 2), _f(sh["over_full_rate"], 2),
                     f"{sh['poses']:,} ({sh['poses'] / max(sh['characters'], 1):.2f})",
                     _f(r["stages_ms"].get("sample_clips", 0) + r["stages_ms"].get("blend_layers", 0), 3),
                     _f(st.get("sample_clips", 0) + st.get("blend_layers", 0), 3),
                     _f(st.get("share_poses"), 3), _f(st.get("copy_shared_poses"), 3)])
    if not rows:
        return []
    step = found[0][2]["step_s"]
    return ([(f"### pose sharing (every character shares, sample times rounded to {_f(step * 1e3, 1)} ms: "
              "one frame)"), ""]
            + _table(["workload", "N", "full ms", "shared ms", "x full", "poses (per character)",
                      "sample + blend ms, full", "sample + blend ms, shared", "share ms", "copy ms"], rows) + [""])


def _memory(report) -> list:
    rows = []
    for w in report["workloads"]:
        big = max(w["results"], key=lambda r: r["n"], default=None)
        if big is None:
            continue
        m = big["memory"]
        rows.append([w["name"], f"{m['state_bytes_per_character']:,.0f}", f"{m['output_bytes_per_character']:,.0f}",
                     f"{m['shared_bytes_per_model'] / 1e3:,.0f} k"])
    return (["### memory per character (bytes)", ""]
            + _table(["workload", "runtime state", "skinned output", "shared per model"], rows) + [""])


def _bandwidth(report) -> list:
    rows = []
    for key in ("bandwidth_start", "bandwidth_end"):
        bw = report.get(key)
        if bw:
            rows.append([key.split("_")[1], _f(bw["numba_fill_GBps"], 1), _f(bw.get("numba_fill_nontemporal_GBps"), 1),
                         _f(bw["numba_copy_GBps"], 1), _f(bw["numpy_copy_GBps"], 1)])
    return (["### bandwidth in the same run (GB/s)", ""]
            + _table(["when", "numba fill", "numba non-temporal fill", "numba copy (read + written)",
                      "numpy copy"], rows) + [""])


def _targets(report) -> list:
    rows = [[t["target"], "" if t["value"] is None else f"{t['value']:.3g}",
             {True: "met", False: "NOT met", None: "n/a"}[t["met"]]] for t in report.get("targets", [])]
    return ["### targets", ""] + _table(["target", "value", ""], rows) + [""]


def _target(machine: dict) -> str:
    """`` (znver4, AVX-512)``: what the code was compiled for (reports from before it was recorded: "")."""
    parts = [machine[k] for k in ("cpu_target", "vector_isa") if machine.get(k)]
    return f" ({', '.join(parts)})" if parts else ""


def markdown(report: dict) -> str:
    m = report.get("machine", {})
    th = m.get("numba_threads", {})
    head = (f"Command: `{report.get('command') or 'oslecs bench'}`; {report.get('frames')} frames after "
            f"{report.get('warmup')} warm-up, medians. Machine: {m.get('cpu')}{_target(m)}, {m.get('cpus')} CPUs, "
            f"numba {th.get('threads')} threads ({th.get('layer')}); load average "
            f"{_f(report.get('load_average_start'), 2)} at the start, {_f(report.get('load_average_end'), 2)} at the end.")
    lines = [head, ""]
    for w in report["workloads"]:
        lines += _workload(w)
    lines += _mixed(report) + _reduced(report) + _shared(report)
    lines += _memory(report) + _bandwidth(report) + _targets(report)
    return "\n".join(lines)


if __name__ == "__main__":
    with open(sys.argv[1]) as f:
        print(markdown(json.load(f)))
