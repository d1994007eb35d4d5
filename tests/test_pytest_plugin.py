"""The pytest plugin, used as a user would: a HIL test in a few lines."""

from tests.conftest import CONFIGS


def test_heave_through_the_hil_bench_fixture(hil_bench):
    run = hil_bench.run("heave", duration_s=8, gates=CONFIGS / "gates" / "loopback_lockstep.yaml")
    assert run.summary["status"] == "ok"
    assert 0.24 < run.metrics["w_final_mps"] < 0.26
    assert run.report.passed, [g.describe() for g in run.report.gate_results if not g.passed]
    assert run.report.html_path.exists() and run.log.exists()
