"""report.py: all outputs staged and renamed together; a failure leaves earlier ones."""
import pytest

from diagnosis import campaigns as K
from valve2d import Sine
from valve2d.sim.diagnosis import diagnose, report


@pytest.fixture(scope="module")
def outcome(tmp_path_factory):
    d = K.write_set(tmp_path_factory.mktemp("one") / "set", K.plan((Sine(0.1 * K.S, 40.0), 0.06, 10000.0)), seed=3)
    return diagnose(d, quick=True, progress=False)


def test_report_and_json_are_written_whole(outcome, tmp_path):
    files = report.write_report(outcome, tmp_path / "d.md", "set")
    report.write_json(outcome.result, tmp_path / "d.json")
    assert (tmp_path / "d.md") in files and (tmp_path / "d.md").read_text().startswith("# Mismatch diagnosis")
    assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]


def test_a_failure_while_writing_leaves_the_earlier_report(outcome, tmp_path, monkeypatch):
    (tmp_path / "d.md").write_text("earlier\n")
    (tmp_path / "d_traces.png").write_bytes(b"earlier png")

    def broken(*args, **kwargs):
        raise RuntimeError("figure failed")
    monkeypatch.setattr(report, "plot_bode", broken)
    with pytest.raises(RuntimeError):
        report.write_report(outcome, tmp_path / "d.md", "set")
    assert (tmp_path / "d.md").read_text() == "earlier\n"
    assert (tmp_path / "d_traces.png").read_bytes() == b"earlier png"
    assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]


def test_no_warning_leaks(outcome, tmp_path, recwarn):
    report.write_report(outcome, tmp_path / "d.md", "set")
    assert not [w for w in recwarn if "matplotlib" in str(w.filename)]
