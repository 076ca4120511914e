"""Plot the integrator accuracy table (docs/benchmarks.md, section 3).

Run: cargo run --release --example integrator_accuracy -- 256 4 60 > accuracy.md
     .venv/bin/python benches/plot_accuracy.py accuracy.md docs/integrator_accuracy.png
"""

import re
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def parse(path: str) -> dict:
    rows: dict = {}
    pattern = re.compile(r"\| (EM|LM) \| ([0-9.]+) \| ([+-][0-9.]+)% \(\+- ([0-9.]+)%\) \|")
    for line in open(path, encoding="utf-8"):
        m = pattern.match(line)
        if m:
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            wall = float(cells[-1])
            rows.setdefault(m.group(1), []).append(
                (float(m.group(2)), float(m.group(3)), float(m.group(4)), wall)
            )
    return rows


def main() -> None:
    rows = parse(sys.argv[1])
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for name, marker in (("EM", "o"), ("LM", "s")):
        data = rows.get(name, [])
        dts = [r[0] for r in data]
        errors = [abs(r[1]) for r in data]
        sigmas = [r[2] for r in data]
        walls = [r[3] for r in data]
        axes[0].errorbar(dts, errors, yerr=sigmas, marker=marker, capsize=3, label=name)
        axes[1].errorbar(walls, errors, yerr=sigmas, marker=marker, capsize=3, label=name)
    for ax in axes:
        ax.set_xscale("log")
        ax.set_yscale("symlog", linthresh=1.0)
        ax.axhline(1.0, color="grey", lw=0.8, ls="--")
        ax.set_ylim(bottom=0.0)
        ax.set_ylabel("|relative error of <E>/N| (%)")
        ax.legend()
    axes[0].set_xlabel("time step dt")
    axes[1].set_xlabel("wall seconds per unit simulated time (N = 256, 1 core)")
    fig.tight_layout()
    fig.savefig(sys.argv[2], dpi=120)


if __name__ == "__main__":
    main()
