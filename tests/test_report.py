"""``teleop compare`` and ``teleop report``: the study runs as a real command, and its page is
opened in headless Chromium, whose DOM after load says what rendered."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from teleop.report.study import Sweep, collect, robustness, stable_up_to

ROOT = Path(__file__).resolve().parents[1]
ARCHS = ("paper", "position-force", "wave", "pd-damping", "tdpa")
BROWSER = shutil.which("chromium") or shutil.which("chromium-browser")


def _teleop(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "teleop", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)  # fmt: skip


def _dom(page: Path) -> str:
    """The page's DOM after its load handlers ran, from headless Chromium."""
    if BROWSER is None:
        if os.environ.get("TELEOP_REQUIRE_BROWSER") == "1":
            pytest.fail("chromium is not installed, and TELEOP_REQUIRE_BROWSER=1 (CI installs it)")
        pytest.skip("chromium is not installed (apt-get install chromium)")
    with tempfile.TemporaryDirectory() as profile:
        flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 f"--user-data-dir={profile}", "--virtual-time-budget=5000", "--dump-dom"]  # fmt: skip
        out = subprocess.run([BROWSER, *flags, page.as_uri()], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("compare")
    r = _teleop("compare", "--out", str(out), "--duration", "3", "--seeds", "2", "--delay-mean", "0,0.3",
                "--workers", "2")  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    assert "wrote" in r.stdout and (out / "report.html").exists()
    return out


@pytest.mark.slow
def test_compare_writes_every_architecture_s_runs_chirp_and_sweep(study: Path) -> None:
    for arch in ARCHS:
        for kind in ("runs", "transparency"):
            doc = json.loads((study / kind / arch / "metrics.json").read_text())
            assert doc["config"]["coupling"]["architecture"] == arch
            assert set(doc["results"]) == {"anfis-dob", "pid"}
            assert ("transparency" in doc["results"]["anfis-dob"]) == (kind == "transparency")
    s = collect(study)
    assert len(s.runs) == 10 and len(s.sweeps) == 1 and not s.problems
    groups = robustness(s.sweeps[0])
    assert set(groups) == {(a, c) for a in ARCHS for c in ("anfis-dob", "pid")}
    assert all(
        [c["x"] for c in cells] == [0.0, 0.3] and all(c["runs"] == 2 for c in cells) for cells in groups.values()
    )


@pytest.mark.slow
def test_the_report_renders_in_chromium_with_every_figure_and_architecture(study: Path) -> None:
    dom = _dom(study / "report.html")
    body = re.search(r"<body([^>]*)>", dom).group(1)
    assert 'data-checked="yes"' in body, body
    shown, total = map(int, re.search(r'data-figures="(\d+)/(\d+)"', body).groups())
    assert total >= 4 and shown == total  # tracking (2 controllers), transparency, the robustness map
    assert int(re.search(r'data-tables="(\d+)"', body).group(1)) >= 12
    head = dom[dom.index("Architectures side by side") : dom.index("<h2>Figures")]
    rows = re.findall(r"<tr[^>]*>(.*?)</tr>", head, re.S)[1:]
    cells = [re.findall(r"<td[^>]*>(.*?)</td>", r) for r in rows]
    assert [(c[0], c[1]) for c in cells] == [(a, k) for a in ARCHS for k in ("anfis-dob", "pid")]
    for c in cells:  # tracking, force, transparency and robustness are all there, for every row
        arch = c[0]
        assert re.fullmatch(r"-?\d+\.\d+", c[2]) and re.fullmatch(r"-?\d+\.\d+", c[4]), c
        assert (c[6] == "-") == (arch == "pd-damping"), c  # no task-space channel energy for joint coupling
        assert re.fullmatch(r"\d+\.\d", c[7]) and c[9] in ("0.3", "0", "none"), c


def test_report_of_nothing_or_of_broken_files_says_so(tmp_path: Path) -> None:
    for name, text in (("bad", "{not json"), ("shape", '{"config": {"sim": {}}, "results": {}}'),
                       ("results", '{"config": {"coupling": {"architecture": "wave", "human": {"model": "chirp"}}},'
                                   ' "results": [1, 2]}')):  # fmt: skip
        (tmp_path / name).mkdir()
        (tmp_path / name / "metrics.json").write_text(text)
    (tmp_path / "live").mkdir()
    (tmp_path / "live" / "run.json").write_text('{"metrics": {"error": "cannot compute metrics: no traces"}}')
    r = _teleop("report", str(tmp_path))
    assert r.returncode == 0 and "0 runs, 0 sweeps" in r.stdout and "skipped" in r.stderr, r.stderr
    page = (tmp_path / "report.html").read_text()
    assert "No runs or sweeps found." in page and "Skipped" in page
    for name in ("bad/metrics.json", "shape/metrics.json", "results/metrics.json", "live/run.json"):
        assert name in page
    r = _teleop("report", str(tmp_path / "missing"))
    assert r.returncode == 2 and "is not a folder" in r.stderr


def test_robustness_counts_divergence_and_the_stable_range() -> None:
    runs = [(0.0, False), (0.0, False), (0.2, False), (0.2, True), (0.4, True)]
    rows = [{"controller": "pid", "delay_mean": x, "diverged": d, "master_slave_rmse_m": 0.01 * (i + 1)}
            for i, (x, d) in enumerate(runs)]  # fmt: skip
    sw = Sweep("s", Path("."), [("delay_mean", [0.0, 0.2, 0.4])], {"coupling": {"architecture": "wave"}}, rows)
    cells = robustness(sw)[("wave", "pid")]
    assert [(c["x"], c["runs"], c["diverged"]) for c in cells] == [(0.0, 2, 0.0), (0.2, 2, 0.5), (0.4, 1, 1.0)]
    assert cells[0]["median"] == pytest.approx(0.015) and cells[1]["median"] == pytest.approx(0.03)
    assert stable_up_to(cells) == 0.0 and stable_up_to(cells[1:]) is None


@pytest.mark.slow
def test_a_damaged_trace_or_sweep_row_is_left_out_not_fatal(study: Path, tmp_path: Path) -> None:
    copy = tmp_path / "copy"
    shutil.copytree(study, copy)
    (copy / "runs" / "wave" / "trace.npz").write_bytes(b"PK\x03\x04 truncated")
    rows = (copy / "sweep" / "sweep.csv").read_text().splitlines()
    head = rows[0].split(",")
    bad = rows[1].split(",")
    bad[head.index("delay_mean")] = "fast"
    (copy / "sweep" / "sweep.csv").write_text("\n".join([rows[0], ",".join(bad), *rows[2:]]) + "\n")
    r = _teleop("report", str(copy))
    assert r.returncode == 0, r.stderr[-2000:]
    s = collect(copy)
    assert sum(c["runs"] for cells in robustness(s.sweeps[0]).values() for c in cells) == len(rows) - 2
