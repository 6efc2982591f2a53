"""The circuit task table (issues 11 and 12): RMSE per task, controller and board, seeds 0-7.

    python studies/circuit_tasks/run.py table  --seeds 0-7 --out results/circuit_tasks   # runs (resumable)
    python studies/circuit_tasks/run.py report --out results/circuit_tasks                # README table

``table`` runs ``toolkit.experiments.run`` for every task (circuit-uss, circuit-switch,
circuit-track), every row (dESN layers 1 and 2, NG-RC, NG-RC delay-aware, LQG, EKF-NMPC)
and both boards (floating point, the paper's emulated board), ``--realisations`` (8)
realisations of root seed 0 (new reservoirs or NG-RC training data, and new noise
streams, per realisation), on the short protocol below; each finished run is one line of ``OUT/runs.jsonl`` (a rerun
skips the lines already there). ``report`` writes ``OUT/table.json`` and the Markdown
table into ``studies/circuit_tasks/README.md`` between the ``<!-- table -->`` marks.

Statistics: per realisation the mean RMSE over its ``repetitions`` scored periods; the
table gives mean +- std over the realisations (population std). The noise floor is measured the
paper's way (``R_n = 5 kOhm``, the USS stable, no input) in floating point and through
the board's ADCs.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from toolkit._io import write_json
from toolkit.experiments import RMSE_DEFINITION, get_experiment, run

TASKS = ("circuit-uss", "circuit-switch", "circuit-track")
#: (row label, --set values); the dESN gives two rows (its layers 1 and 2)
ROWS = (("desn", {"controller": "desn"}),
        ("ngrc", {"controller": "ngrc"}),
        ("ngrc-delay2", {"controller": "ngrc", "ngrc_delay": 2}),
        ("lqg", {"controller": "lqg"}),
        ("ekf-nmpc", {"controller": "ekf-nmpc"}))  # an SQP solve per 1 us tick: ~1 min per realisation
BOARDS = ("none", "paper")
#: the short protocol of the table: one realisation per seed, 3 scored periods of 2048 us
#: after 1024 us of settling
PROTOCOL = {"repetitions": 3, "settle": 1024e-6}
#: the paper's figures (Sec. VIII, circuit-switch on the board): layer 1, layer 2, floor
PAPER_MV = {"layer 1": (131.1, 6.9), "layer 2": (26.9, 0.8), "floor": 13.1}
HERE = Path(__file__).resolve().parent


def _seed_list(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(x) for x in text.split(",")]


def _key(task, row, board, seed):
    return f"{task}|{row}|{board}|{seed}"


def table(seeds, out: Path, tasks=TASKS, rows=None, boards=BOARDS, realisations=8) -> None:
    """Run every (task, row, board, seed) not yet in ``OUT/runs.jsonl``."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "runs.jsonl"
    done = set()
    if path.exists():
        done = {json.loads(line)["key"] for line in path.read_text().splitlines() if line.strip()}
    for task in tasks:
        exp = get_experiment(task)
        for row, sets in ROWS:
            if rows and row not in rows:
                continue
            for board in boards:
                if row == "ngrc-delay2" and board == "none":
                    continue  # no latency in floating point: the plain law
                for seed in seeds:
                    key = _key(task, row, board, seed)
                    if key in done:
                        continue
                    tic = time.perf_counter()
                    sets = {"realisations": realisations, **sets}
                    res = run(exp, seed=seed, overrides={**PROTOCOL, **sets, "board": board}, figures=False)
                    ex = res.extra
                    rec = dict(key=key, task=task, row=row, board=board, seed=seed, status=res.status,
                               realisations=sets["realisations"],
                               per_realisation=[lay.to_json().get("control_rmse_realisations")
                                                for lay in res.layers],
                               rmse=[lay.control_rmse_mean for lay in res.layers],
                               rmse_std=[lay.control_rmse_std for lay in res.layers],
                               noise_floor=ex.get("noise_floor_rmse"), uncontrolled=res.uncontrolled_error,
                               emulation=ex.get("emulation"), wall_seconds=time.perf_counter() - tic)
                    with path.open("a") as fh:
                        fh.write(json.dumps(rec) + "\n")
                    print(f"{key}: {rec['status']} RMSE "
                          + ", ".join("-" if v is None else f"{1e3 * v:.1f} mV" for v in rec["rmse"])
                          + f" ({rec['wall_seconds']:.0f} s)", flush=True)


def _stat(values):
    v = [x for x in values if x is not None and np.isfinite(x)]
    if not v:
        return None
    return dict(mean=float(np.mean(v)), std=float(np.std(v)), n=len(v))


def _cell(st, n_seeds):
    if st is None:
        return "diverged"
    txt = f"{1e3 * st['mean']:.1f} ± {1e3 * st['std']:.1f}"
    return f"{txt} (n={st['n']})" if st["n"] == n_seeds else f"{txt} ({st['n']}/{n_seeds})"


def _merged(old_md: str, new_md: str) -> str:
    """The README's table with each cell that ``new_md`` has (not "–") taken from it, the
    rest kept: a run of some rows updates those cells only."""
    def rows(md):
        return {line.split(" | ")[0]: line for line in md.splitlines() if line.startswith("| ")}
    new = rows(new_md)
    out = []
    for line in old_md.splitlines():
        key = line.split(" | ")[0]
        if line.startswith("| ") and key in new and not line.startswith("| row |"):
            a = line.strip("|").split(" | ")
            b = new[key].strip("|").split(" | ")
            cells = [y.strip() if y.strip() != "–" else x.strip() for x, y in zip(a, b)] if len(a) == len(b) else b
            line = "| " + " | ".join(c.strip() for c in cells) + " |"
        out.append(line)
    return "\n".join(out)


def report(out: Path, merge: bool = False) -> dict:
    """Aggregate ``runs.jsonl`` into ``table.json`` and the README's Markdown table
    (``merge``: only the cells these runs have replace the README's; the noise-floor and
    paper lines are kept)."""
    recs = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines() if line.strip()]
    labels = [("dESN layer 1", "desn", 0), ("dESN layer 2", "desn", 1), ("NG-RC", "ngrc", 0),
              ("NG-RC, delay-aware (2 ticks)", "ngrc-delay2", 0), ("LQG", "lqg", 0),
              ("EKF-NMPC", "ekf-nmpc", 0)]
    cells, lines = {}, []
    seeds = sorted({r["seed"] for r in recs})
    head = "| row | " + " | ".join(f"{t} float | {t} board" for t in TASKS) + " |"
    lines += [head, "|---|" + "---|---|" * len(TASKS)]
    for label, row, layer in labels:
        parts = []
        for task in TASKS:
            for board in BOARDS:
                sel = [r for r in recs if r["task"] == task and r["row"] == row and r["board"] == board]
                if not sel:
                    parts.append("–")
                    continue
                vals = [v for r in sel if len(r["per_realisation"]) > layer
                        for v in (r["per_realisation"][layer] or [])]
                st = _stat(vals)
                cells[f"{task}|{label}|{board}"] = dict(stat=st, seeds=[r["seed"] for r in sel], values=vals)
                parts.append(_cell(st, sum(r["realisations"] for r in sel)))
        lines.append(f"| {label} | " + " | ".join(parts) + " |")
    floors = []
    for board in BOARDS:
        st = _stat([r["noise_floor"] for r in recs if r["board"] == board])
        floors.append(f"{1e3 * st['mean']:.1f}" if st else "–")
    lines.append("| noise floor (measured, R_n = 5 kΩ) | "
                 + " | ".join(f"{floors[0]} | {floors[1]}" for _ in TASKS) + " |")
    lines.append(f"| paper (Sec. VIII, the board): layer 1 / layer 2 / floor | – | – | – | "
                 f"{PAPER_MV['layer 1'][0]} ± {PAPER_MV['layer 1'][1]} / {PAPER_MV['layer 2'][0]} ± "
                 f"{PAPER_MV['layer 2'][1]} / {PAPER_MV['floor']} | – | – |")
    walls = {}
    for r in recs:
        em = r.get("emulation") or {}
        if r["board"] == "paper" and em.get("real_time_factor"):
            walls.setdefault(r["row"], []).append(em["real_time_factor"])
    md = "\n".join(lines)
    summary = dict(rmse_definition=RMSE_DEFINITION, protocol=PROTOCOL, seeds=seeds, cells=cells,
                   board_real_time_factor={k: float(np.median(v)) for k, v in walls.items()},
                   markdown=md)
    write_json(out / "table.json", summary)
    readme = HERE / "README.md"
    text = readme.read_text()
    a, b = "<!-- table -->", "<!-- /table -->"
    if a in text and b in text:
        if merge:
            kept = [ln for ln in md.splitlines() if not ln.startswith(("| noise floor", "| paper"))]
            md = _merged(text[text.index(a) + len(a):text.index(b)].strip(), "\n".join(kept))
        text = text[:text.index(a) + len(a)] + "\n" + md + "\n" + text[text.index(b):]
        readme.write_text(text)
    print(md)
    print("board real-time factor (simulated s per wall s, median):",
          {k: f"{v:.2g}" for k, v in summary["board_real_time_factor"].items()})
    return summary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("command", choices=("table", "report"))
    ap.add_argument("--out", type=Path, default=Path("results/circuit_tasks"))
    ap.add_argument("--seeds", default="0", help="root seeds (each runs --realisations realisations)")
    ap.add_argument("--realisations", type=int, default=8)
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument("--rows", default="", help="comma list of rows (default: all)")
    ap.add_argument("--boards", default=",".join(BOARDS))
    ap.add_argument("--merge", action="store_true",
                    help="report: replace only the README cells these runs have")
    a = ap.parse_args(argv)
    tic = time.perf_counter()
    if a.command == "table":
        table(_seed_list(a.seeds), a.out, tasks=tuple(a.tasks.split(",")),
              rows=tuple(x for x in a.rows.split(",") if x), boards=tuple(a.boards.split(",")),
              realisations=a.realisations)
    else:
        report(a.out, merge=a.merge)
    print(f"{a.command}: {time.perf_counter() - tic:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
