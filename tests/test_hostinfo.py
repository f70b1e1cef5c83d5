"""The host facts a soak and a bench report (``teleop.hostinfo``): the preemption model above all."""

from __future__ import annotations

import os
import platform

from teleop.hostinfo import host_facts, preemption_from

NONE_DYNAMIC = "CONFIG_PREEMPT_BUILD=y\nCONFIG_PREEMPT_NONE=y\n# CONFIG_PREEMPT is not set\nCONFIG_PREEMPT_DYNAMIC=y\n"


def test_the_build_default_is_read_from_the_kernel_config() -> None:
    assert preemption_from(NONE_DYNAMIC, "quiet", None) == {"model": "none", "source": "build config", "dynamic": True}
    rt = "CONFIG_PREEMPTION=y\nCONFIG_PREEMPT_RT=y\n"
    assert preemption_from(rt, "", None)["model"] == "rt"
    voluntary = "CONFIG_PREEMPT_VOLUNTARY=y\n# CONFIG_PREEMPT_DYNAMIC is not set\n"
    assert preemption_from(voluntary, "", None) == {"model": "voluntary", "source": "build config", "dynamic": False}


def test_the_command_line_overrides_only_a_dynamic_kernel_and_debugfs_tells_what_is_in_use() -> None:
    assert preemption_from(NONE_DYNAMIC, "quiet preempt=full nomodule", None)["model"] == "full"
    static = NONE_DYNAMIC.replace("CONFIG_PREEMPT_DYNAMIC=y", "# CONFIG_PREEMPT_DYNAMIC is not set")
    assert preemption_from(static, "preempt=full", None)["model"] == "none"  # no switch without PREEMPT_DYNAMIC
    live = preemption_from(NONE_DYNAMIC, "preempt=voluntary", "none voluntary (full) lazy\n")
    assert live == {"model": "full", "source": "debugfs", "dynamic": True}


def test_nothing_to_read_is_an_unknown_model_not_a_guess() -> None:
    assert preemption_from(None, "", None) == {"model": None, "source": None, "dynamic": False}


def test_this_hosts_facts() -> None:
    h = host_facts()
    assert h["kernel"] == os.uname().release and h["cores"] == os.cpu_count()
    assert h["python"] == platform.python_version()
    assert h["preemption"]["model"] in (None, "none", "voluntary", "full", "lazy", "rt")


def test_an_rt_kernel_stays_rt_whatever_dynamic_mode_it_runs() -> None:
    rt = "CONFIG_PREEMPT=y\nCONFIG_PREEMPT_RT=y\nCONFIG_PREEMPT_DYNAMIC=y\n"
    got = preemption_from(rt, "preempt=lazy", "full (lazy)\n")
    assert got["model"] == "rt" and got["mode"] == "lazy" and got["dynamic"]


def test_the_command_line_is_read_as_the_kernel_reads_it() -> None:
    assert preemption_from(NONE_DYNAMIC, "preempt=foo", None)["model"] == "none"  # unknown: the default stays
    assert preemption_from(NONE_DYNAMIC, "preempt=voluntary preempt=full", None)["model"] == "full"  # the last
    assert preemption_from(NONE_DYNAMIC, "quiet -- preempt=full", None)["model"] == "none"  # init's, not the kernel's


def test_without_a_config_uname_tells_what_it_can() -> None:
    assert preemption_from(None, "", None, "#1 SMP PREEMPT_RT Mon Jan 1") == {"model": "rt", "source": "uname",
                                                                            "dynamic": False}  # fmt: skip
    assert preemption_from(None, "", None, "#1 SMP PREEMPT_DYNAMIC Mon")["model"] is None  # dynamic, model unknown
    assert preemption_from(None, "preempt=full", None, "#1 SMP PREEMPT_DYNAMIC Mon")["model"] == "full"
