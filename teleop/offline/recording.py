"""Rerun layer for offline runs: one recording, one entity subtree per controller.

Entity layout under ``/<controller>``: ``x/{desired,master,slave}`` [m],
``q/{master,slave}`` [rad], ``dq/{master,slave}`` [rad/s],
``force/{f_h,F_s_hat,f_e}`` [N], ``dob/slave`` (estimate and true, [N m]),
``anfis/w_norm`` [N], ``tau/{master,slave}`` [N m], ``delay/{m2s,s2m}`` [s]
on the send time, ``error/impedance`` [m], and ``arms/{master,slave,path}``
line strips drawn at 30 Hz. Time series go in with ``send_columns`` (one call
per entity), never per-sample ``log``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from common.config import Config
from common.model.arm import elbow_position
from common.runtime.rerun_frames import APP_ID, VIEW_Y_RANGE, view_points
from common.sim.metrics import impedance_error
from common.sim.result import SimResult

ARM_HZ = 30.0


def _series(rec: rr.RecordingStream, path: str, t: np.ndarray, values: np.ndarray, names: list[str]) -> None:
    values = np.asarray(values, dtype=float).reshape(len(t), -1)
    rec.log(path, rr.SeriesLines(names=names), static=True)
    rec.send_columns(path, indexes=[rr.TimeColumn("sim_time", duration=t)], columns=rr.Scalars.columns(scalars=values))


def _arms(rec: rr.RecordingStream, prefix: str, cfg: Config, r: SimResult) -> None:
    every = max(1, round(1.0 / (ARM_HZ * cfg.sim.dt)))
    rec.log(f"{prefix}/arms/path", rr.LineStrips2D([view_points(r.xd)], colors=[[220, 40, 40]], radii=0.004),
            static=True)  # fmt: skip
    for side, p, color in (("master", cfg.master.arm, [40, 90, 220]), ("slave", cfg.slave.arm, [230, 230, 230])):
        q = getattr(r, side)["q"]
        x = getattr(r, side)["x"]
        for k in range(0, r.steps, every):
            rec.set_time("sim_time", duration=float(r.t[k]))
            e = elbow_position(p.k, (float(q[k, 0]), float(q[k, 1])))
            strip = view_points([[0.0, 0.0], e, x[k]])
            rec.log(f"{prefix}/arms/{side}", rr.LineStrips2D([strip], colors=[color], radii=0.02))


def blueprint(controllers: list[str]) -> rrb.Blueprint:
    """One tab per controller: arms on the left, the time series on the right."""
    tabs = []
    for c in controllers:
        p = f"/{c}"
        tabs.append(
            rrb.Horizontal(
                rrb.Spatial2DView(
                    origin=f"{p}/arms", name=f"{c} arms",
                    visual_bounds=rrb.VisualBounds2D(x_range=[-1.0, 1.5], y_range=VIEW_Y_RANGE),
                ),
                rrb.Grid(
                    rrb.TimeSeriesView(origin=f"{p}/x", name="task position [m]"),
                    rrb.TimeSeriesView(origin=f"{p}/q", name="joint angle [rad]"),
                    rrb.TimeSeriesView(origin=f"{p}/force", name="force [N]"),
                    rrb.TimeSeriesView(origin=f"{p}/dob", name="DOB [N m]"),
                    rrb.TimeSeriesView(origin=f"{p}/error", name="impedance error [m]"),
                    rrb.TimeSeriesView(origin=f"{p}/delay", name="delay [s]"),
                    rrb.TimeSeriesView(origin=f"{p}/passivity", name="port energy [J], damper (tdpa)"),
                ),
                column_shares=[1, 2],
                name=c,
            )
        )  # fmt: skip
    return rrb.Blueprint(rrb.Tabs(*tabs))


def save_offline(path: Path, cfg: Config, results: dict[str, SimResult], recording_id: str) -> None:
    """Write every controller's run into one .rrd file at ``path``."""
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
    rec.save(str(path))
    rec.send_blueprint(blueprint(list(results)))
    for name, r in results.items():
        p, t, m, s = f"/{name}", r.t, r.master, r.slave
        xy = ["x", "y"]
        _series(rec, f"{p}/x/desired", t, r.xd, xy)
        for side, cols in (("master", m), ("slave", s)):
            _series(rec, f"{p}/x/{side}", t, cols["x"], xy)
            _series(rec, f"{p}/q/{side}", t, cols["q"], ["q1", "q2"])
            _series(rec, f"{p}/dq/{side}", t, cols["dq"], ["dq1", "dq2"])
            _series(rec, f"{p}/tau/{side}", t, cols["tau"], ["tau1", "tau2"])
        _series(rec, f"{p}/force/f_h", t, m["f_meas"], xy)
        _series(rec, f"{p}/force/F_s_hat", t, m["f_coupling"], xy)
        _series(rec, f"{p}/force/f_e", t, s["f_coupling"], xy)
        _series(rec, f"{p}/dob/slave", t, np.hstack([s["d_hat"], s["d_true"]]), ["d_hat1", "d_hat2", "d1", "d2"])
        _series(rec, f"{p}/anfis/w_norm", t, np.column_stack([m["w_norm"], s["w_norm"]]), ["master", "slave"])
        for side, cols in (("master", m), ("slave", s)):  # tdpa: port energies and the passivity controller
            _series(rec, f"{p}/passivity/{side}_energy", t, cols["energy"], ["E_in", "E_out"])
            _series(rec, f"{p}/passivity/{side}_damper", t, cols["pc"], ["passivity controller"])
        err = np.column_stack([
            np.linalg.norm(impedance_error(cfg, cols, cols["xd"], cols["dxd"]), axis=1) for cols in (m, s)
        ])  # fmt: skip
        _series(rec, f"{p}/error/impedance", t, err, ["master", "slave"])
        for d in ("m2s", "s2m"):
            arr = getattr(r, f"delays_{d}")
            if len(arr):
                _series(rec, f"{p}/delay/{d}", arr[:, 0], arr[:, 1], [d])
        _arms(rec, p, cfg, r)
    rec.flush()
    rec.disconnect()
