"""Regenerates the benchmark pages of the docs from the committed result CSVs.

Run by ``conf.py`` at every build (and runnable alone: ``python docs/make_results.py``).
Reads only files under ``benchmarks/results/``; writes ``docs/_generated/bench_<name>.rst``,
one file per benchmark, which the page ``docs/benchmarks/<name>.rst`` includes (image paths
are relative to those pages).
"""

from __future__ import annotations

import csv
import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
OUT = Path(__file__).resolve().parent / "_generated"


def _load_benchmark(name: str):
    if str(ROOT / "benchmarks") not in sys.path:  # the harness (coinbench) is not installed
        sys.path.insert(0, str(ROOT / "benchmarks"))
    spec = importlib.util.spec_from_file_location(
        f"_bench_{name}", ROOT / "benchmarks" / f"{name}.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _table(header: list[str], rows: list[list[str]]) -> str:
    out = [".. list-table::", "   :header-rows: 1", ""]
    for row in [header, *rows]:
        out.append("   * - " + str(row[0]))
        out.extend(f"     - {cell}" for cell in row[1:])
    return "\n".join(out) + "\n"


def coin_defaults() -> str:
    folder = RESULTS / "coin_defaults"
    runs = sorted((folder / "runs").glob("*.json")) if (folder / "runs").exists() else []
    if not runs:
        return "No finished runs are committed yet.\n"
    bench = _load_benchmark("coin_defaults")
    loaded = bench.load_runs(folder)
    selection = [r for r in loaded if r["seed"] in bench.SELECTION_SEEDS]
    heldout = [r for r in loaded if r["seed"] not in bench.SELECTION_SEEDS]
    header = ["env", "config", "seeds", "final return", "AUC", "solved", "iterations", "offset"]

    def table(runs: list[dict]) -> str:
        rows = [
            [
                r["env"],
                r["config"],
                str(r["seeds"]),
                f"{r['final_mean']:.1f} [{r['final_lo']:.1f}, {r['final_hi']:.1f}]",
                f"{r['auc_mean']:.1f} [{r['auc_lo']:.1f}, {r['auc_hi']:.1f}]",
                f"{r['solved']}/{r['seeds']}",
                f"{r['iterations_mean']:.1f}",
                f"{r['offset_mean']:.2f}",
            ]
            for r in bench.summary_rows(runs)
        ]
        return _table(header, rows)

    OUT.mkdir(exist_ok=True)
    bench.plot(OUT, selection)  # one PNG per env, from the run CSVs of seeds 0-4
    text = (
        f"{len(loaded)} finished runs (``benchmarks/coin_defaults.py``; command and machine in "
        "``benchmarks/results/coin_defaults/README.md``). Final return: mean of the last 10 "
        "training episodes, mean over seeds [95% bootstrap CI]; AUC: mean return per env step; "
        "solved: seeds whose final return meets the target (CartPole-v1 475, MountainCar-v0 "
        "-110). Seeds 0-4, the seeds the defaults were chosen on:\n\n"
    )
    text += table(selection)
    if heldout:
        text += "\nHeld-out seeds, run after the defaults were chosen (not pooled with 0-4):\n\n"
        text += table(heldout)
    for env in bench.BUDGETS:
        if (OUT / f"{env}.png").exists():
            text += f"\n.. image:: ../_generated/{env}.png\n   :width: 90%\n"
    return text


def csv_table(path: Path, note: str) -> str:
    text = ""
    if not path.exists():
        return text + "No results are committed yet.\n"
    with path.open(newline="") as fh:
        reader = list(csv.reader(fh))
    text += note + "\n\n" + _table(reader[0], reader[1:])
    return text


def value_family() -> str:
    """Each value-based variant without and with dual-COIN (``value_family.csv``)."""
    folder = RESULTS / "value_family"
    path = folder / "value_family.csv"
    text = ""
    if not path.exists():
        return text + "No results are committed yet.\n"
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))

    def num(x: str) -> str:
        return "nan" if x in ("", "nan") else f"{float(x):.1f}"

    body = [
        [
            r["env"],
            f"{r['variant']} (``{r['without_coin']}`` / ``{r['with_coin']}``)",
            f"{r['seeds_without']} / {r['seeds_with']}",
            f"{num(r['auc_without'])} / {num(r['auc_with'])}",
            f"{num(r['auc_diff'])} [{num(r['auc_diff_lo'])}, {num(r['auc_diff_hi'])}]",
            f"{num(r['final_without'])} / {num(r['final_with'])}",
            r["effect"],
        ]
        for r in rows
    ]
    header = [
        "env",
        "variant (without / with COIN)",
        "seeds",
        "AUC without / with",
        "AUC difference [95% CI]",
        "final without / with",
        "effect",
    ]
    text += (
        "``python benchmarks/dqn_suite.py run --envs CartPole-v1 MountainCar-v0 --strategies "
        "egreedy dual-coin egreedy-double-n3 dual-coin-double-n3 egreedy-per dual-coin-per "
        "--out benchmarks/results/value_family``; see ``benchmarks/results/value_family/"
        "README.md``. Difference: with COIN minus without, 95% bootstrap CI. These dual-COIN "
        "runs used the all-action loss at weight 1 (the default before 2026-12-14; now 0.3).\n\n"
    )
    text += _table(header, body)
    text += "".join(
        f"\n.. image:: ../../benchmarks/results/value_family/{png.name}\n   :width: 100%\n"
        for png in sorted(folder.glob("*_value_family.png"))
    )
    return text


def dqn_suite() -> str:
    """The six-domain suite's tables: per env and strategy, the paper's claims, the aggregate."""
    folder = RESULTS / "dqn_suite"
    text = ""
    summary = folder / "summary.csv"
    if not summary.exists():
        return text + "No results are committed yet.\n"
    with summary.open(newline="") as fh:
        rows = list(csv.DictReader(fh))

    def num(x: str, digits: int = 1) -> str:
        return "nan" if x in ("", "nan") else f"{float(x):.{digits}f}"

    def ci(r: dict, key: str, digits: int) -> str:
        return (
            f"{num(r[key + '_mean'], digits)} "
            f"[{num(r[key + '_lo'], digits)}, {num(r[key + '_hi'], digits)}]"
        )

    body = []
    for r in rows:
        d = 3 if r["env"].startswith("MiniGrid") else 1
        stt = r["stt_median"]
        body.append(
            [
                r["env"],
                f"``{r['strategy']}`` / {r.get('loss', '')}",
                r["seeds"],
                r["budget"],
                ci(r, "auc", d),
                ci(r, "final", d),
                f"{'never' if stt == 'inf' else num(stt, 0)} ({r['stt_reached']}/{r['seeds']})",
            ]
        )
    text += (
        "``python benchmarks/dqn_suite.py run --out benchmarks/results/dqn_suite`` (resumable) "
        "and ``python benchmarks/dqn_suite.py summary --out benchmarks/results/dqn_suite``; "
        "command, machine and what is still running in ``benchmarks/results/dqn_suite/"
        "README.md``. AUC: mean training return over the budget; final: mean of the last 10 "
        "training episodes; both mean over seeds [95% bootstrap CI]. Steps to threshold: "
        "median over seeds (seeds that reached it / seeds).\n\n"
    )
    text += _table(
        ["env", "strategy", "seeds", "budget", "AUC", "final return", "steps to threshold"], body
    )
    claims = folder / "claims.csv"
    if claims.exists():
        with claims.open(newline="") as fh:
            crow = list(csv.DictReader(fh))
        text += "\nThe paper's claims (criterion in :mod:`coinbench.protocol`):\n\n"
        text += _table(
            ["env", "claim", "COIN variant", "verdict", "AUC difference vs the baselines"],
            [
                [
                    c["env"],
                    c["claim"],
                    f"``{c['coin_variant']}`` / {c.get('loss', '')}"
                    + (" (mixed losses)" if c.get("protocol", "same loss") != "same loss" else ""),
                    f"**{c['verdict']}**",
                    c["auc_difference_vs_baselines"],
                ]
                for c in crow
            ],
        )
    agg = folder / "aggregate.csv"
    if agg.exists():
        with agg.open(newline="") as fh:
            arow = list(csv.DictReader(fh))
        text += "\nAggregate: interquartile mean of per-env normalised scores [95% stratified bootstrap CI]:\n\n"
        text += _table(
            ["strategy", "envs", "runs", "IQM AUC", "IQM final"],
            [
                [
                    f"``{a['strategy']}`` / {a.get('loss', '')}",
                    a["envs"],
                    a["runs"],
                    f"{num(a['iqm_auc'], 3)} [{num(a['iqm_auc_lo'], 3)}, {num(a['iqm_auc_hi'], 3)}]",
                    f"{num(a['iqm_final'], 3)} [{num(a['iqm_final_lo'], 3)}, {num(a['iqm_final_hi'], 3)}]",
                ]
                for a in arow
            ],
        )
    text += "".join(
        f"\n.. image:: ../../benchmarks/results/dqn_suite/{png.name}\n   :width: 100%\n"
        for png in sorted(folder.glob("*.png"))
    )
    return text


def bridge() -> str:
    text = csv_table(
        RESULTS / "bridge" / "claims.csv",
        "``python benchmarks/bridge.py``; command, machine and setup in "
        "``benchmarks/results/bridge/README.md``. Criteria were fixed before the first run.",
    )
    return text + "".join(
        f"\n.. image:: ../../benchmarks/results/bridge/{panel}.png\n   :width: 48%\n"
        for panel in ("h15_det", "h15_stoch", "h31_det", "h31_stoch", "ns7_det", "ns7_stoch")
        if (RESULTS / "bridge" / f"{panel}.png").exists()
    )


def _md_row(line: str) -> list[str]:
    """The cells of a Markdown table row, code spans as reST literals."""
    return [c.strip().replace("`", "``") for c in line.strip("|").split("|")]


def coin_screen() -> str:
    """The screen's table and verdicts, as ``select`` wrote them into ``selection.md``."""
    path = RESULTS / "coin_screen" / "selection.md"
    rows, verdicts = [], []
    for line in path.read_text().splitlines():
        if line.startswith("|") and not line.startswith("|---"):
            rows.append(_md_row(line))
        elif line.startswith(("- ", "Highest passing", "No candidate")):
            verdicts.append(line.replace("`", "``"))
    header, body = rows[0], rows[1:]
    note = (
        "Mean normalised AUC over the selection seeds 0-1 (``benchmarks/coin_screen.py select``, "
        "from ``benchmarks/results/coin_screen/selection.md``):\n\n"
    )
    items = [v for v in verdicts if v.startswith("- ")]
    closing = [v for v in verdicts if not v.startswith("- ")]
    return (
        note + _table(header, body) + "\n" + "\n".join(items) + "\n\n" + "\n\n".join(closing) + "\n"
    )


def _markdown_to_rst(text: str, heading: str = "-") -> str:
    """The subset of Markdown a verdict file uses: ``##`` headings, tables, ``-`` lists, text."""
    out: list[str] = []
    rows: list[list[str]] = []

    def flush() -> None:
        if rows:
            out.extend([_table(rows[0], rows[1:]), ""])
            rows.clear()

    for line in text.splitlines():
        if line.startswith("|"):
            if not line.startswith("|---"):
                rows.append(_md_row(line))
            continue
        flush()
        line = line.replace("`", "``")
        if line.startswith("# "):
            continue  # the page has its own title
        if line.startswith("## "):
            title = line[3:].strip()
            title = title[0].upper() + title[1:]
            out.extend([title, heading * len(title), ""])
        else:
            if line.startswith("- ") and out and out[-1] and not out[-1].startswith("- "):
                out.append("")  # a list needs a blank line before it
            out.append(line)
    flush()
    return "\n".join(out).strip() + "\n"


def coin_confirm() -> str:
    """The current defaults' verdict, as ``coin_confirm.py verdict`` wrote it."""
    path = RESULTS / "coin_confirm" / "verdict_coin-ending-egreedy.md"
    return _markdown_to_rst(path.read_text())


def main() -> None:
    OUT.mkdir(exist_ok=True)
    pages = {
        "coin_defaults": coin_defaults(),
        "bridge": bridge(),
        "dqn_suite": dqn_suite(),
        "value_family": value_family(),
        "coin_screen": coin_screen(),
        "coin_confirm": coin_confirm(),
        "table1": csv_table(
            RESULTS / "table1" / "table1.csv",
            "``python benchmarks/table1.py``; see ``benchmarks/results/table1/README.md``.",
        ),
    }
    for name, text in pages.items():
        (OUT / f"bench_{name}.rst").write_text(text)


if __name__ == "__main__":
    main()
