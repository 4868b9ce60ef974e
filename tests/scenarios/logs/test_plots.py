"""Plots: PNG files are written, are not blank, and show what they promise (shading, failure marks, scene)."""
import matplotlib

matplotlib.use("Agg")

import matplotlib.image as mpimg  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from helpers import kinematic_log  # noqa: E402

from planner import build_plan  # noqa: E402
from scenarios.logs.compare import compare_logs  # noqa: E402
from scenarios.logs.format import read_log  # noqa: E402
from scenarios.logs.plots import PlotError, plot_compare, plot_cup_path, plot_run, resolve_scene  # noqa: E402
from twin.scene import SceneDescription  # noqa: E402


@pytest.fixture(scope="module")
def plan():
    return build_plan()


@pytest.fixture(scope="module")
def log(tmp_path_factory, plan):
    return kinematic_log(tmp_path_factory.mktemp("plots") / "log.csv", plan)


def image(path):
    assert path.exists()
    assert path.stat().st_size > 20_000  # a real figure, not an empty canvas
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] > 400 and img.shape[1] > 800
    return img[..., :3]


def count_color(img, rgb, tol=0.06):
    return int(np.all(np.abs(img - np.asarray(rgb) / 255.0) < tol, axis=-1).sum())


def red_pixels(img):
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(((r > 0.7) & (g < 0.15) & (b < 0.25)).sum())


def test_plot_run_shades_the_line_and_marks_failures(log, plan, tmp_path):
    clean = image(plot_run(log, tmp_path / "run.png"))
    assert clean.std() > 0.05
    # the A=>B shading (a light amber) covers a good part of both axes
    shade = count_color(clean, (251, 236, 203), tol=0.04)
    assert shade > 5_000
    exps = [{"name": "max_sag_mm <= 2", "passed": False, "time": 11.0, "message": "3.1 mm"},
            {"name": "drag_mm == 0", "passed": True},
            type("E", (), {"name": "smooth", "passed": False, "time": None})()]
    marked = image(plot_run(log, tmp_path / "run_fail.png", expectations=exps, samples=plan.sample(0.01)))
    assert red_pixels(marked) > red_pixels(clean) + 500


def test_plot_run_from_a_plan_alone(plan, tmp_path):
    img = image(plot_run(None, tmp_path / "plan.png", samples=plan.sample(0.01)))
    assert img.std() > 0.05
    with pytest.raises(PlotError):
        plot_run(None, tmp_path / "nothing.png")


def test_plot_compare(log, tmp_path):
    df = log.df.copy()
    df["q_2"] += np.radians(1.0)
    df["t"] += 0.03
    df.to_csv(tmp_path / "b.csv", index=False)
    b = read_log(tmp_path / "b.csv")
    res = compare_logs(log, b, tolerances={"joint_max_deg": 0.5})
    img = image(plot_compare(log, b, res, tmp_path / "cmp.png"))
    assert img.shape[0] > 1000  # one row per joint plus the cup row
    # the title turns red when a tolerance fails
    assert red_pixels(img) > 200
    again = image(plot_compare(log, b, None, tmp_path / "cmp2.png"))
    assert again.shape == img.shape


def test_plot_cup_path_draws_the_scene(log, plan, tmp_path):
    img = image(plot_cup_path(log, tmp_path / "cup.png", planned=plan))
    blocks = count_color(img, (233, 196, 106), tol=0.05)
    pad = count_color(img, (183, 228, 199), tol=0.05)
    assert blocks > 500 and pad > 500
    # moving the pad moves pixels: the scene override is used
    moved = image(plot_cup_path(log, tmp_path / "cup2.png", planned=plan,
                                scene={"pad_center": (-0.30, 0.20), "pad_size": (0.16, 0.16)}))
    assert count_color(moved, (183, 228, 199), tol=0.05) > 1.5 * pad
    only_plan = image(plot_cup_path(None, tmp_path / "cup3.png", planned=plan.sample(0.01).q))
    assert only_plan.std() > 0.05


def test_plots_draw_the_twin_scene():
    default = resolve_scene(None)
    assert isinstance(default, SceneDescription)
    assert default.slot_a == (0.15, 0.35, 0.20) and default.blocks == ((0.40, 0.12), (0.40, -0.12))
    sc = resolve_scene({"pad_top": 0.2})
    assert sc.pad_top == 0.2 and sc.slot_a == default.slot_a
    assert resolve_scene(default.replace(block_size=0.04)).block_size == 0.04
    with pytest.raises(PlotError, match="pad_cnter"):
        resolve_scene({"pad_cnter": [0, 0]})
    with pytest.raises(PlotError, match="SceneDescription"):
        resolve_scene(42)
