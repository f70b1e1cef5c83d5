"""The master process (the operator's side): ``python -m master``.

A ``SideProcess`` (``common.runtime.sideloop``) with what only the master has: the
operator's live input device (``master.opinput``; under ``coupling.human.model =
"device"``), the forces the operator applies and feels and the desired path as Rerun
entities, and the recording's blueprint and path drawing, which it sends once for the
whole run.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from common.runtime.process import serve
from common.runtime.rerun_frames import Table
from common.runtime.sideloop import RECORD_COLUMN, SideProcess
from common.runtime.sideloop import parser as side_parser
from master import opinput

Input = opinput.EvdevInput | opinput.ScriptInput


def parser() -> argparse.ArgumentParser:
    p = side_parser("master")
    p.add_argument("--input", default=None, metavar="SPEC",
                   help="live operator input (coupling.human.model = 'device'): auto (default: the first "
                        "joystick, else mouse), evdev:PATH, script:FILE (t,u_x,u_y rows) or none")  # fmt: skip
    return p


def operator_input(spec: str | None, model: str) -> Input | None:
    """The master's input source: ``spec`` (default ``auto`` under the device model, else none)."""
    if spec is None:
        spec = "auto" if model == "device" else "none"
    elif spec != "none" and model != "device":
        raise ValueError(f"--input {spec}: needs coupling.human.model = 'device' (it is {model!r})")
    return opinput.open_input(spec)


class MasterProcess(SideProcess):
    """The master side, with the operator's input device when the config asks for one."""

    def __init__(self, args: argparse.Namespace) -> None:
        super().__init__("master", args)
        model = self.cfg.coupling.human.model
        self.input = operator_input(args.input, model)
        self.input_live = False
        if self.input is not None:
            self.tick_hook = self.poll_input
        if model == "device":
            what = self.input.describe() if self.input else "no input device found"
            self.events.append({"t": None, "level": "INFO", "text": f"operator input: {what}"})
            print(f"[master] operator input: {what}; the hand model drives while it is not live", file=sys.stderr)

    def poll_input(self, t: float) -> None:
        """The operator device's newest reading into the side; a change of liveness is an event."""
        u = self.input.poll(t)
        self.side.set_operator_input(u)
        if (u is not None) != self.input_live:
            self.input_live = u is not None
            if self.input_live:
                self.note(f"operator input live ({self.input.describe()})")
            else:
                self.note("operator input lost; the hand model drives", "WARN")

    def rerun_layout(self) -> Table:
        c = RECORD_COLUMN
        return [*super().rerun_layout(),
                ("/force/f_h", c["f_meas"], 2, ["f_h x", "f_h y"]),
                ("/force/F_s_hat", c["f_coupling"], 2, ["F_s_hat x", "F_s_hat y"]),
                ("/x/desired", c["xd"], 2, ["desired x", "desired y"])]  # fmt: skip

    def declare_static(self) -> None:
        """The recording's blueprint and the planned path, once for the run (the slave sends neither)."""
        self.log.send_side_blueprint()
        period = 2 * np.pi / max(self.cfg.path.omega, 1e-3)
        path = [self.side.path(t)[0] for t in np.linspace(0.0, period, 400)]
        self.log.static_strip("/arms/path", path, (220, 40, 40), 0.004)

    def close(self) -> None:
        if self.input is not None:
            self.input.close()
        super().close()


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    return serve("master", lambda: MasterProcess(args), args.switch_interval_us)
