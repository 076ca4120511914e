"""Plot the integrator accuracy table (docs/benchmarks.md, section 3).

Run: cargo run --release --example integrator_accuracy > docs/integrator_accuracy.md
     .venv/bin/python benches/plot_accuracy.py docs/integrator_accuracy.md \
         docs/integrator_accuracy.png
"""

import re
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

ERROR = re.compile(r"([+-][0-9.]+)% \(\+- ([0-9.]+)%\)")


def parse(path: str) -> dict:
    """Rows per integrator: (dt, (E error, sigma), (MSD error, sigma), wall)."""
    rows: dict = {}
    for line in open(path, encoding="utf-8"):
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 6 or cells[0] not in ("EM", "LM"):
            continue
        energy, msd = ERROR.match(cells[2]), ERROR.match(cells[4])
        if not (energy and msd):
            continue
        rows.setdefault(cells[0], []).append(
            (
                float(cells[1]),
                (float(energy.group(1)), float(energy.group(2))),
                (float(msd.group(1)), float(msd.group(2))),
                float(cells[-1]),
            )
        )
    return rows


def main() -> None:
    rows = parse(sys.argv[1])
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for name, marker in (("EM", "o"), ("LM", "s")):
        data = rows.get(name, [])
        dts = [r[0] for r in data]
        walls = [r[3] for r in data]
        for ax, x, column in ((axes[0], dts, 1), (axes[1], walls, 1), (axes[2], dts, 2)):
            errors = [abs(r[column][0]) for r in data]
            sigmas = [r[column][1] for r in data]
            ax.errorbar(x, errors, yerr=sigmas, marker=marker, capsize=3, label=name)
    for ax, quantity in zip(axes, ("<E>/N", "<E>/N", "MSD(t = 10)")):
        ax.set_xscale("log")
        ax.set_yscale("symlog", linthresh=1.0)
        ax.axhline(1.0, color="grey", lw=0.8, ls="--")
        ax.set_ylim(bottom=0.0)
        ax.set_ylabel(f"|relative error of {quantity}| (%)")
        ax.legend()
    axes[0].set_xlabel("time step dt")
    axes[1].set_xlabel("wall seconds per unit simulated time (N = 256, 1 core)")
    axes[2].set_xlabel("time step dt")
    fig.tight_layout()
    fig.savefig(sys.argv[2], dpi=120)


if __name__ == "__main__":
    main()
