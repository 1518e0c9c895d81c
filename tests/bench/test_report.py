"""`stl-bench report` from tiny runs: Markdown tables, curve PNGs, Welch's t-test."""

from __future__ import annotations

import math

import matplotlib.image
import pytest

from stl_bench.report import ReportError, build_report, load_run, welch_t_test
from tests.bench.runs import DMC_TASK, METAWORLD_TASK, trained


def test_report_builds_tables_and_curves(tmp_path):
    runs = [trained("metaworld", METAWORLD_TASK, "sac").run_dir, trained("metaworld", METAWORLD_TASK, "pebble").run_dir,
            trained("dmc", DMC_TASK, "sac").run_dir]  # fmt: skip
    markdown = build_report(runs, tmp_path)
    assert (tmp_path / "report.md").read_text().strip() == markdown.strip()
    lines = markdown.splitlines()
    header = next(line for line in lines if line.startswith("| task | "))
    assert header == "| task | pebble | sac |"
    row = next(line for line in lines if line.startswith(f"| {METAWORLD_TASK} |"))
    sac_run = load_run(runs[0])
    final = sac_run.values["success_rate"][0, -1]
    assert f"{final:.2f} ± 0.00 (n=1, 2000 steps)" in row
    assert any(line.startswith("## DMControl: fitness F") for line in lines)
    for name in (f"curves-metaworld-{METAWORLD_TASK}.png", f"curves-dmc-{DMC_TASK}.png"):
        image = matplotlib.image.imread(tmp_path / name)
        assert image.shape[0] > 100 and image.shape[1] > 100
        assert f"]({name})" in markdown


def test_welch_t_test_by_hand():
    a, b = [1.0, 2.0, 3.0, 4.0], [2.0, 4.0, 6.0, 8.0]
    # mean 2.5 vs 5, variances 5/3 and 20/3: t = -2.5 / sqrt(5/12 + 20/12) = -2.5 / sqrt(25/12).
    t, p = welch_t_test(a, b)
    assert t == pytest.approx(-2.5 / math.sqrt(25 / 12))
    # Welch-Satterthwaite dof: (25/12)^2 / ((5/12)^2/3 + (20/12)^2/3) = 3 * 625 / 425.
    from scipy import stats

    assert p == pytest.approx(2 * stats.t.sf(abs(t), 3 * 625 / 425))


def test_welch_needs_two_seeds_and_known_methods(tmp_path):
    runs = [trained("metaworld", METAWORLD_TASK, "sac").run_dir, trained("metaworld", METAWORLD_TASK, "pebble").run_dir]
    with pytest.raises(ReportError, match=">= 2 seeds"):
        build_report(runs, tmp_path, welch=("pebble", "sac"))
    with pytest.raises(ReportError, match="no run labelled"):
        build_report(runs, tmp_path, welch=("mrn", "sac"))
    with pytest.raises(ReportError, match="not a run directory"):
        build_report([tmp_path], tmp_path)


def test_welch_line_in_report_for_two_seeded_methods(tmp_path):
    """Two methods with 4 seeds each, logged by the real run logger: the report carries the test."""
    import json

    from stl_bench.config import RunConfig
    from stl_bench.runlog import RunLogger

    finals = {"pebble": [10.0, 20.0, 30.0, 40.0], "stl-pebble": [60.0, 70.0, 80.0, 100.0]}
    runs = []
    for algo, values in finals.items():
        run_dir = tmp_path / algo
        cfg = RunConfig(suite="metaworld", task="door-open", algo=algo, feedback=100).resolved()
        run_dir.mkdir()
        (run_dir / "config.json").write_text(json.dumps({"config": cfg.to_dict(), "seeds": [0, 1, 2, 3]}))
        logger = RunLogger(run_dir, [0, 1, 2, 3], resume_step=None, tensorboard=False)
        for seed, value in enumerate(values):
            for step, scale in ((10_000, 0.5), (20_000, 1.0)):
                logger.log(seed, step, "eval", {"success_rate": value * scale, "fitness": 0.0, "true_return": 0.0})
        logger.close()
        runs.append(run_dir)
    markdown = build_report(runs, tmp_path / "report", welch=("stl-pebble", "pebble"))
    t, p = welch_t_test(finals["stl-pebble"], finals["pebble"])
    line = f"Welch's t-test on door-open, stl-pebble vs pebble: t = {t:.2f}, p = {p:.3g} (significant at 0.05)"
    assert line in markdown
    assert "77.50 ± 17.08 (n=4, 20000 steps)" in markdown  # mean and sample std of the final values
    # The command line takes several pairs: each gets its line.
    from stl_bench.cli import main

    out = tmp_path / "cli-report"
    assert main(["report", *map(str, runs), "--out", str(out), "--welch", "stl-pebble", "pebble",
                 "--welch", "pebble", "stl-pebble"]) == 0  # fmt: skip
    written = (out / "report.md").read_text()
    assert line in written and f"pebble vs stl-pebble: t = {-t:.2f}, p = {p:.3g}" in written
