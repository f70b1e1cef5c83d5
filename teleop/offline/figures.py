"""The paper's Figs. 7-10 redrawn from offline runs (matplotlib, optional extra).

Panels follow the paper: 7 (a) task-space positions with the desired path,
(b) joint angles; 8 (a) joint velocities, (b) DOB estimate against the true
disturbance; 9 (a) adaptive weights, (b) force tracking; 10 (a) control
inputs, (b) comparison of the methods (slave impedance error over time).
Figures 7-10(a) show the paper's controller when it was run, else the first.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from common.config import Config
from common.sim.metrics import impedance_error
from common.sim.result import SimResult

COLORS = {"anfis-dob": "tab:blue", "anfis": "tab:cyan", "dob": "tab:purple", "rbf": "black",
          "pid": "tab:green", "nominal": "tab:gray"}  # fmt: skip


def pyplot():  # type: ignore[no-untyped-def]
    """matplotlib's pyplot on the Agg backend (files only), or a clear exit when matplotlib is missing."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:  # pragma: no cover - depends on the install
        raise SystemExit("figures need matplotlib: pip install -e '.[figures]' (or pass --no-figures)") from err
    return plt


def write_figures(cfg: Config, results: dict[str, SimResult], folder: Path) -> list[Path]:
    """Write fig07..fig10 PNGs into ``folder``; return their paths."""
    plt = pyplot()
    folder.mkdir(parents=True, exist_ok=True)
    name = "anfis-dob" if "anfis-dob" in results else next(iter(results))
    r = results[name]
    t, m, s = r.t, r.master, r.slave
    paths = []

    def save(fig, stem: str) -> None:
        fig.suptitle(f"{stem.split('_', 1)[1].replace('_', ' ')} ({name}, seed {r.seed})")
        fig.tight_layout()
        p = folder / f"{stem}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 5))
    a.plot(r.xd[:, 0], r.xd[:, 1], "r-", lw=1.5, label="desired x_d")
    a.plot(m["x"][::20, 0], m["x"][::20, 1], "b.", ms=2, label="master")
    a.plot(s["x"][:, 0], s["x"][:, 1], "k-", lw=1, label="slave")
    a.set(xlabel="x [m]", ylabel="y [m]", title="(a) task-space positions", aspect="equal")
    a.legend()
    for j, ls in ((0, "-"), (1, "--")):
        b.plot(t, m["q"][:, j], "b" + ls, lw=1, label=f"master q{j + 1}")
        b.plot(t, s["q"][:, j], "k" + ls, lw=1, label=f"slave q{j + 1}")
    b.set(xlabel="t [s]", ylabel="joint angle [rad]", title="(b) joint angles")
    b.legend()
    save(fig, "fig07_position_tracking")

    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 5))
    for j, ls in ((0, "-"), (1, "--")):
        a.plot(t, m["dq"][:, j], "b" + ls, lw=1, label=f"master dq{j + 1}")
        a.plot(t, s["dq"][:, j], "k" + ls, lw=1, label=f"slave dq{j + 1}")
    a.set(xlabel="t [s]", ylabel="joint velocity [rad/s]", title="(a) joint velocities")
    a.legend()
    for j, c in ((0, "tab:blue"), (1, "tab:orange")):
        b.plot(t, s["d_true"][:, j], color=c, lw=2, alpha=0.4, label=f"true lumped d{j + 1}")
        b.plot(t, s["d_hat"][:, j], color=c, lw=0.8, label=f"DOB estimate d{j + 1}")
        b.plot(t, s["d_ext"][:, j], color=c, ls=":", lw=1, label=f"external d{j + 1}")
    b.set(xlabel="t [s]", ylabel="slave joint disturbance [N m]", title="(b) disturbance estimation")
    b.legend(fontsize=7)
    save(fig, "fig08_velocity_and_dob")

    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 5))
    a.plot(t, m["w_norm"], "b", label="master |W|_F")
    a.plot(t, s["w_norm"], "k", label="slave |W|_F")
    a.plot(t, s["f_comp"][:, 0], "k:", lw=0.8, label="slave F_nn,x")
    a.plot(t, s["f_comp"][:, 1], "k--", lw=0.8, label="slave F_nn,y")
    a.set(xlabel="t [s]", ylabel="[N]", title="(a) adaptive weights")
    a.legend()
    for j, ax_name in ((0, "x"), (1, "y")):
        b.plot(t, m["f_coupling"][:, j], lw=1, label=f"reflected F_s_hat,{ax_name} (master)")
        b.plot(t, s["f_coupling"][:, j], lw=1, ls="--", label=f"environment f_e,{ax_name} (slave)")
    b.set(xlabel="t [s]", ylabel="force [N]", title="(b) force tracking")
    b.legend()
    save(fig, "fig09_weights_and_force")

    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 5))
    for j, ls in ((0, "-"), (1, "--")):
        a.plot(t, m["tau"][:, j], "b" + ls, lw=1, label=f"master tau{j + 1}")
        a.plot(t, s["tau"][:, j], "k" + ls, lw=1, label=f"slave tau{j + 1}")
    a.set(xlabel="t [s]", ylabel="torque [N m]", title="(a) control inputs")
    a.legend()
    for cname, rr in results.items():
        err = np.linalg.norm(impedance_error(cfg, rr.slave, rr.slave["xd"], rr.slave["dxd"]), axis=1)
        b.semilogy(rr.t, np.maximum(err, 1e-9), color=COLORS.get(cname), lw=1, label=cname)
    b.set(xlabel="t [s]", ylabel="|x_s - x_ideal| [m]", title="(b) comparison of methods (slave)")
    b.legend()
    save(fig, "fig10_inputs_and_comparison")
    return paths
