"""The SITL process's truth log carries the cables' state, and `log plot` draws it: the load in
the altitude and 3-D figures and a cable-tension figure, from a real run of the process."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from coop_fc.flightlog.plot import plot_logs
from coop_fc.flightlog.reader import FlightLog
from sitl.process import TRUTH_TOPIC, TruthSample
from sitl.truth_log import read_truth
from tests.sitl_process.conftest import start_sitl

pytestmark = pytest.mark.process


def test_truth_log_has_cable_state_and_plots_load_and_tensions(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    run = start_sitl(tmp_path)
    time.sleep(1.0)
    run.stop()
    log = FlightLog(run.out_dir / "sitl-truth.mcap")
    samples = [s for _, s in log.decoded(TRUTH_TOPIC, TruthSample)]
    assert len(samples) >= 50
    n_cables = len(samples[0].cable_tensions_n)
    assert n_cables == len(samples[0].vehicles) == len(samples[0].cable_slack)
    truth = read_truth(log)
    assert truth.names == ("leader", "follower")
    assert truth.tension_n.shape == (len(samples), n_cables)
    assert np.all(np.isfinite(truth.tension_n)) and np.all(truth.tension_n >= 0.0)
    # A slack cable pulls with no force.
    assert np.all(truth.tension_n[truth.slack] == 0.0)
    assert truth.load_p[-1] == pytest.approx(samples[-1].load.position_enu_m)

    import matplotlib.figure

    labels: dict[str, set[str]] = {}
    save = matplotlib.figure.Figure.savefig

    def recording_savefig(fig: Any, path: Any, **kw: Any) -> None:
        labels[Path(path).stem] = {ln.get_label() for ax in fig.axes for ln in ax.get_lines()}
        save(fig, path, **kw)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", recording_savefig)
    written = {p.stem for p in plot_logs([log], tmp_path / "fig")}
    assert {"altitudes", "trajectory_3d", "cable_tensions"} <= written
    assert "load" in labels["altitudes"] and "load" in labels["trajectory_3d"]
    assert {f"cable {i}" for i in range(n_cables)} == labels["cable_tensions"]
    assert "leader (truth)" in labels["altitudes"]
