"""The loop-latency benchmark runs end to end and writes its figures (no timing is asserted)."""

from __future__ import annotations

import json
from pathlib import Path

from qpwipe.bench import hygiene_configs
from qpwipe.cli.bench import main


def test_settings_differ_in_what_they_name() -> None:
    settings = hygiene_configs()
    assert list(settings) == ["full", "one-sleep", "no-rt-sched", "no-gc", "off"]
    assert settings["full"].hygiene == settings["one-sleep"].hygiene
    assert settings["full"].sleep_chunk_s is not None
    assert settings["one-sleep"].sleep_chunk_s is None
    assert settings["off"].sleep_chunk_s is None and not settings["off"].hygiene.disable_gc


def test_benchmark_writes_every_figure(tmp_path: Path, capsys) -> None:
    out = tmp_path / "loop.json"
    assert main(["--seconds", "1.5", "--configs", "full", "one-sleep",
                 "--throughput-seconds", "0.3", "--json", str(out)]) == 0
    results = json.loads(out.read_text())
    assert set(results["runs"]) == {"full", "one-sleep"}
    for name, run in results["runs"].items():
        assert run["cycles"] >= 1000, name
        for key in ("p50", "p90", "p99", "p99.9", "max"):
            assert run["compute_us"][key] > 0.0
        assert 0 <= run["misses"] <= run["cycles"]
        assert run["solver_failures"] == 0
    assert results["runs"]["one-sleep"]["sleep_chunk_s"] is None
    assert results["throughput"]["steps"] > 0
    assert results["machine"]["numpy_add7_ns"] > 0.0
    printed = capsys.readouterr().out
    assert "[full]" in printed and "[throughput]" in printed
