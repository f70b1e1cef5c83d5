"""What a timing figure depends on besides the code: the host's CPU, kernel and its preemption model.

``teleop soak`` and ``teleop bench`` put ``host_facts()`` in their JSON, so two
results can be told apart by machine. The preemption model matters most to
the real-time loops: under ``none`` a task inside a system call keeps its CPU,
even against a SCHED_FIFO loop whose deadline has come, until it reaches a
preemption point (docs/processes.md: loops). A kernel built with ``PREEMPT_DYNAMIC``
chooses its model at boot (``preempt=`` on its command line) and, where
debugfs allows, at run time (``/sys/kernel/debug/sched/preempt``).
"""

from __future__ import annotations

import gzip
import os
import platform
import re
from pathlib import Path
from typing import Any

MODELS = {"PREEMPT_NONE": "none", "PREEMPT_VOLUNTARY": "voluntary", "PREEMPT": "full",
          "PREEMPT_LAZY": "lazy", "PREEMPT_RT": "rt"}  # fmt: skip


DYNAMIC_MODES = ("none", "voluntary", "full", "lazy")  # what ``preempt=`` and debugfs can choose


def preemption_from(config: str | None, cmdline: str, debugfs: str | None, uname_version: str = "") -> dict[str, Any]:
    """The preemption model from the kernel's build config text (``/proc/config.gz``), its command
    line, debugfs's ``sched/preempt`` (the model in use in parentheses) and, without a config,
    ``uname -v``; each may be missing. ``model`` is None when nothing tells; ``source`` says
    which one did. An RT kernel stays ``rt`` whatever dynamic mode it runs (``mode``)."""
    built: str | None = None
    dynamic = False
    source = None
    if config is not None:
        on = {m.group(1) for m in re.finditer(r"^CONFIG_(\w+)=y$", config, re.M)}
        dynamic = "PREEMPT_DYNAMIC" in on
        for key in ("PREEMPT_RT", "PREEMPT_LAZY", "PREEMPT", "PREEMPT_VOLUNTARY", "PREEMPT_NONE"):
            if key in on:
                built, source = MODELS[key], "build config"
                break
    elif uname_version:  # e.g. "#1 SMP PREEMPT_DYNAMIC ...": flags, not always the model
        dynamic = "PREEMPT_DYNAMIC" in uname_version
        if "PREEMPT_RT" in uname_version:
            built, source = "rt", "uname"
        elif re.search(r"\bPREEMPT\b", uname_version):
            built, source = "full", "uname"
    mode, mode_source = None, None
    kernel_args = cmdline.split(" -- ")[0]  # what follows " -- " goes to init
    boot = [v for v in re.findall(r"(?:^|\s)preempt=(\w+)", kernel_args) if v in DYNAMIC_MODES]
    if boot and dynamic:
        mode, mode_source = boot[-1], "kernel command line"  # the kernel takes the last one
    live = re.search(r"\((\w+)\)", debugfs or "")
    if live:
        mode, mode_source, dynamic = live.group(1), "debugfs", True
    out: dict[str, Any] = {"model": built, "source": source, "dynamic": dynamic}
    if mode is not None:
        if built == "rt":
            out["mode"] = mode
        else:
            out |= {"model": mode, "source": mode_source}
    return out


def _read(path: str) -> str | None:
    try:
        if path.endswith(".gz"):
            with gzip.open(path, "rt", encoding="ascii", errors="replace") as f:
                return f.read()
        return Path(path).read_text(encoding="ascii", errors="replace")
    except OSError:  # missing, or refused (debugfs on a locked-down host)
        return None


def _cpu_model() -> str | None:
    text = _read("/proc/cpuinfo") or ""
    m = re.search(r"^model name\s*:\s*(.+)$", text, re.M)
    return m.group(1).strip() if m else platform.processor() or None


def host_facts() -> dict[str, Any]:
    """CPU model and count, kernel release, preemption model, cpuidle driver, Python version."""
    idle = _read("/sys/devices/system/cpu/cpuidle/current_driver")
    config = _read("/proc/config.gz") or _read(f"/boot/config-{platform.release()}")
    cmdline = _read("/proc/cmdline") or ""
    return {
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "kernel": platform.release(),
        "preemption": preemption_from(config, cmdline, _read("/sys/kernel/debug/sched/preempt"), platform.version()),
        "cpuidle_driver": None if idle is None else idle.strip(),
        "python": platform.python_version(),
    }
