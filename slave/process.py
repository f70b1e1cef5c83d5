"""The slave process (the manipulator's side): ``python -m slave``.

A ``SideProcess`` (``common.runtime.sideloop``) with the slave's own Rerun entity: the
force its environment puts on it.
"""

from __future__ import annotations

import argparse

from common.runtime.process import serve
from common.runtime.rerun_frames import Table
from common.runtime.sideloop import RECORD_COLUMN, SideProcess, parser


class SlaveProcess(SideProcess):
    """The slave side."""

    def __init__(self, args: argparse.Namespace) -> None:
        super().__init__("slave", args)

    def rerun_layout(self) -> Table:
        return [*super().rerun_layout(), ("/force/f_e", RECORD_COLUMN["f_coupling"], 2, ["f_e x", "f_e y"])]


def main(argv: list[str] | None = None) -> int:
    args = parser("slave").parse_args(argv)
    return serve("slave", lambda: SlaveProcess(args), args.switch_interval_us)
