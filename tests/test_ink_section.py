"""The scenario's [ink] table: its shapes reach the simulator's ink grid, cell for cell."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from qpwipe.apps.ink_section import InkConfig, ink_mask
from qpwipe.apps.scenario import (
    Scenario,
    load_scenario,
    scenario_from_dict,
    scenario_ink_scene,
    scenario_to_toml,
)
from qpwipe.apps.wipe.job import make_backend
from qpwipe.apps.wipe.plan import scenario_plan
from qpwipe.backends.mujoco.config import SceneConfig
from qpwipe.backends.mujoco.ink import InkArea, InkGrid
from qpwipe.cli import main as cli_main
from qpwipe.errors import ConfigError, QpwipeValueError
from qpwipe.motion.ink import InkRectangle


def _grid(data: dict) -> InkGrid:
    return scenario_ink_scene(scenario_from_dict(data)).make_ink_grid()


def test_the_default_ink_is_the_scenes_annulus_cell_for_cell() -> None:
    legacy = SceneConfig().make_ink_grid()  # the scene's own annulus, from its InkArea
    grid = scenario_ink_scene(Scenario()).make_ink_grid()
    assert grid.area is None  # made from the [ink] mask
    np.testing.assert_array_equal(grid.x_centers, legacy.x_centers)
    np.testing.assert_array_equal(grid.y_centers, legacy.y_centers)
    np.testing.assert_array_equal(grid.inked, legacy.inked)
    assert scenario_from_dict({}).ink == InkConfig()


def test_a_rectangle_inks_the_cells_inside_it() -> None:
    grid = _grid({"ink": {"shape": "rectangle", "center_m": [0.1, -0.05],
                          "size_m": [0.10, 0.05], "cell_m": 0.005}})
    # the grid starts at the rectangle's corner: 20 x 10 cell centres inside it
    assert grid.inked.shape == (10, 20) and grid.n_cells == 200
    centers = grid.cell_centers()
    assert centers[:, 0].min() == pytest.approx(0.05 + 0.0025)
    assert centers[:, 1].max() == pytest.approx(-0.025 - 0.0025)


def test_the_shape_is_named_by_its_keys_and_a_rotated_rectangle_is_one() -> None:
    data = {"ink": {"center_m": [0.0, 0.0], "size_m": [0.2, 0.04], "angle_rad": 0.5,
                    "cell_m": 0.002}}
    assert scenario_from_dict(data).ink.kind == "rectangle"
    grid = _grid(data)
    np.testing.assert_array_equal(
        grid.inked, InkRectangle((0.0, 0.0), (0.2, 0.04), 0.5).rasterize(0.002).mask)
    assert grid.n_cells * 0.002**2 == pytest.approx(0.2 * 0.04, rel=0.03)


def test_polygons_from_the_file() -> None:
    triangle = [[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]]
    square = [[0.15, 0.15], [0.2, 0.15], [0.2, 0.2], [0.15, 0.2]]
    grid = _grid({"ink": {"polygons": [triangle, square], "cell_m": 0.002}})
    inked = grid.cell_centers()
    # an independent point-in-shape test of each centre
    in_triangle = (inked[:, 0] >= 0) & (inked[:, 1] >= 0) & (inked.sum(axis=1) <= 0.1)
    in_square = np.all((inked >= 0.15) & (inked <= 0.2), axis=1)
    assert np.all(in_triangle | in_square)
    assert grid.n_cells * 0.002**2 == pytest.approx(0.5 * 0.1 * 0.1 + 0.05 * 0.05, rel=0.05)


def test_a_known_pixel_lands_on_a_known_board_point_in_the_simulators_grid(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A 5 x 8 px image, 8 x 5 cm on the board centred at (0.1, -0.05) m: pixel (row 3,
    column 6), 1 cm square, has its centre at x = 0.1 - 0.04 + 6.5 cm, y = -0.05 + 0.025 -
    3.5 cm. The image path is relative to the scenario file, not to the working folder."""
    pixels = np.ones((5, 8, 3))
    pixels[3, 6] = 0.0
    folder = tmp_path / "scenario"
    folder.mkdir()
    mpimg.imsave(folder / "dot.png", pixels)
    (folder / "dot.toml").write_text(
        '[ink]\nimage = "dot.png"\nsize_m = [0.08, 0.05]\norigin_m = [0.1, -0.05]\n'
        "cell_m = 0.001\n")
    monkeypatch.chdir(tmp_path)
    scenario = load_scenario(folder / "dot.toml")
    assert scenario.ink.image == str((folder / "dot.png").resolve())
    backend = make_backend(scenario)
    try:
        cells = backend.ink.cell_centers()  # the simulator's own grid
    finally:
        backend.close()
    assert cells.shape == (100, 2)  # 10 x 10 cells of 1 mm in the 1 cm pixel
    np.testing.assert_allclose(cells.mean(axis=0), [0.125, -0.06], atol=1e-12)
    assert cells[:, 0].min() > 0.12 and cells[:, 0].max() < 0.13
    assert cells[:, 1].min() > -0.065 and cells[:, 1].max() < -0.055


def test_the_written_scenario_reads_back_the_same_ink(tmp_path: Path) -> None:
    mpimg.imsave(tmp_path / "w.png", np.zeros((2, 2, 3)))
    scenario = scenario_from_dict({"ink": {"image": str(tmp_path / "w.png"),
                                           "size_m": [0.1, 0.1], "threshold": 0.3}})
    (tmp_path / "copy.toml").write_text(scenario_to_toml(scenario))
    assert load_scenario(tmp_path / "copy.toml").ink == scenario.ink
    polygons = scenario_from_dict({"ink": {"polygons": [[[0, 0], [0.1, 0], [0, 0.1]]]}})
    (tmp_path / "poly.toml").write_text(scenario_to_toml(polygons))
    assert load_scenario(tmp_path / "poly.toml").ink == polygons.ink


@pytest.mark.parametrize(("ink", "named"), [
    ({"shape": "rectangle", "center_m": [0, 0]}, "needs size_m"),
    ({"image": "no-such.png", "size_m": [0.1, 0.1]}, "no-such.png"),
    ({"image": "x.png", "size_m": [0.1, 0.1], "angle_rad": 0.1}, "angle_rad: not a key"),
    ({"shape": "hexagon"}, "shape must be one of"),
    ({"shape": "rectangle", "center_m": [0.25, 0], "size_m": [0.2, 0.1]}, "on the board"),
    ({"r_outer_m": 0.1}, "both r_inner_m and r_outer_m"),
    ({"cell_m": 0.0}, "cell_m"),
    ({"size": [0.1, 0.1]}, "ink.size: unknown key"),
])
def test_bad_ink_is_refused_naming_it(ink: dict, named: str) -> None:
    with pytest.raises(ConfigError, match=r"\[ink\]|ink\.") as caught:
        scenario_from_dict({"ink": ink})
    assert named in str(caught.value)


def test_the_ink_cell_is_set_in_the_ink_table_only() -> None:
    with pytest.raises(ConfigError, match=r"scene\.ink_cell_m: unknown key"):
        scenario_from_dict({"scene": {"ink_cell_m": 0.004}})
    assert scenario_from_dict({"ink": {"cell_m": 0.004}}).scene.ink_cell_m == 0.004


def test_a_pattern_that_is_not_one_is_refused() -> None:
    with pytest.raises(ConfigError, match="task"):
        scenario_from_dict({"task": {"pattern": "zigzag"}})
    with pytest.raises(ConfigError, match="task"):
        scenario_from_dict({"task": {"overlap": 1.0}})


def test_a_grid_from_a_mask_wipes_as_one_from_an_area() -> None:
    """The same cells, wiped by the same pad moves: the same cells wiped, at the same times."""
    area = InkArea.rectangle(-0.05, 0.07, -0.04, 0.03)
    by_area = InkGrid(area, 0.005, 0.025)
    mask = InkRectangle((0.01, -0.005), (0.12, 0.07)).rasterize(0.005)
    by_mask = InkGrid.from_mask(mask, 0.025)
    np.testing.assert_array_equal(by_mask.inked, by_area.inked)
    rng = np.random.default_rng(3)
    for k, (x, y) in enumerate(rng.uniform(-0.08, 0.08, size=(40, 2))):
        assert by_mask.update(x, y, 5.0, 0.1 * k) == by_area.update(x, y, 5.0, 0.1 * k)
    np.testing.assert_array_equal(by_mask.first_wiped_t(), by_area.first_wiped_t())
    with pytest.raises(QpwipeValueError, match="must be an InkMask"):
        InkGrid.from_mask(area, 0.025)  # type: ignore[arg-type]


def test_a_scene_refuses_a_mask_that_does_not_fit() -> None:
    mask = InkRectangle((0.0, 0.0), (0.1, 0.1)).rasterize(0.004)
    with pytest.raises(QpwipeValueError, match="must be ink_cell_m"):
        SceneConfig(ink_mask=mask)
    with pytest.raises(QpwipeValueError, match="not both"):
        SceneConfig(ink_mask=mask, ink_cell_m=0.004, ink_area=InkArea.rectangle(0, 0.1, 0, 0.1))
    off = InkRectangle((0.28, 0.0), (0.1, 0.1)).rasterize(0.005)
    with pytest.raises(QpwipeValueError, match="on the board surface"):
        SceneConfig(ink_mask=off)


def test_the_pattern_option_reaches_the_run(tmp_path: Path) -> None:
    config = tmp_path / "short.toml"
    config.write_text('[run]\nmax_duration_s = 0.2\n[ink]\nshape = "rectangle"\n'
                      "center_m = [0.0, 0.0]\nsize_m = [0.1, 0.06]\n")
    out = tmp_path / "o"
    assert cli_main(["wipe", "--pattern", "spiral", "--config", str(config), "--no-figures",
                     "--out", str(out)]) == 1  # stopped at 0.2 s: not completed
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["pattern"] == "spiral" and metrics["plan_time_lower_bound_s"] > 0.0
    assert metrics["ink_cells"] == 20 * 12
    assert load_scenario(out / "scenario.toml").task.pattern == "spiral"
    assert ink_mask(load_scenario(out / "scenario.toml").ink, 0.025).n_cells == 240


@pytest.mark.parametrize(("name", "cells"), [("rectangle", 60 * 40), ("word", 252)])
def test_the_shipped_scenarios_load_from_anywhere(name: str, cells: int, tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    path = Path(__file__).resolve().parents[1] / "examples" / "data" / f"{name}.toml"
    monkeypatch.chdir(tmp_path)  # the word's image is found next to its scenario
    scenario = load_scenario(path)
    assert scenario.task.pattern == "raster"
    assert ink_mask(scenario.ink, scenario.scene.pad.radius_m).n_cells == cells


def test_a_pattern_that_cannot_cover_the_ink_on_the_board_is_refused_before_the_run(
        tmp_path: Path) -> None:
    config = tmp_path / "wide.toml"
    config.write_text('[task]\npattern = "spiral"\n[ink]\nshape = "rectangle"\n'
                      "center_m = [0.0, 0.0]\nsize_m = [0.59, 0.3]\n")
    out = tmp_path / "o"
    assert cli_main(["wipe", "--config", str(config), "--out", str(out)]) == 2
    # nothing ran, nothing written (the command checks the output folder first)
    assert not out.exists() or not any(out.iterdir())
    with pytest.raises(ConfigError, match=r"task\.pattern = 'spiral'.*leaves the pad's area"):
        scenario_plan(load_scenario(config))
