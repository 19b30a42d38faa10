"""benchmarks/friction_grid.py: the period-2 loop model against its closed form, and one grid
row end to end."""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

_SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "friction_grid.py"


def _load_script():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("friction_grid", _SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


grid = _load_script()


@pytest.mark.parametrize("alpha", [0.05, 0.171, 0.467, 1.0])
@pytest.mark.parametrize("kp", [0.0, 0.2, 0.5])
def test_critical_friction_is_the_period_2_condition_in_closed_form(alpha, kp) -> None:
    """Without the integrator, the map's root leaves the unit circle at z = -1, where a
    one-cycle delay is a sign change and the filter's gain is ``alpha / (2 - alpha)``:
    ``c_n kp + c_t mu (1 + alpha / (2 - alpha)) = 1`` for the filtered feedforward,
    ``c_n kp + c_t mu 2 alpha / (2 - alpha) = 1`` for the latest-force one."""
    c_n, c_t = 0.913, 1.172
    nyquist = alpha / (2.0 - alpha)
    expected = {"filtered": (1.0 - c_n * kp) / (c_t * (1.0 + nyquist)),
                "latest": (1.0 - c_n * kp) / (c_t * 2.0 * nyquist)}
    for law, mu_critical in expected.items():
        found = grid.critical_friction(c_n, c_t, law, kp, 0.0, alpha, mu_max=50.0)
        assert found == pytest.approx(mu_critical, abs=2e-4), law
        # and the root that leaves is the period-2 one
        roots = np.linalg.eigvals(grid.loop_matrix(c_n, c_t, found + 1e-3, law, kp, 0.0, alpha))
        worst = roots[np.argmax(np.abs(roots))]
        assert worst.real < 0.0 and abs(worst.imag) < 1e-6


def test_critical_friction_is_inf_where_the_loop_holds() -> None:
    assert math.isinf(grid.critical_friction(0.913, 0.0, "latest", 0.2, 0.03, 0.171))
    with pytest.raises(ValueError, match="law"):
        grid.loop_matrix(0.9, 1.0, 0.5, "lagged", 0.2, 0.03, 0.171)


@pytest.mark.slow
def test_one_grid_row_end_to_end(tmp_path: Path) -> None:
    """A friction-1.0 row at twice the speed meets its targets and reports no chatter."""
    out = tmp_path / "grid.json"
    done = subprocess.run(
        [sys.executable, str(_SCRIPT), "--laps", "1", "--friction", "1.0", "--force", "10",
         "--speed", "2", "--json", str(out), "--markdown", str(tmp_path / "grid.md")],
        capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr
    (row,) = json.loads(out.read_text())["rows"]
    assert row["friction"] == 1.0 and row["lap_duration_s"] == 2.5
    assert row["missed"] == [] and row["completed"]
    assert row["chatter_n"] < 0.05 and row["chatter_from_deg"] is None
    assert "1 of 1 rows meet every target." in (tmp_path / "grid.md").read_text()
