"""No joint is drawn in the "expectation failed" red: a red trace must mean a failure."""
import colorsys

from matplotlib.colors import to_rgb

from scenarios.logs import plots


def _hue_deg(c):
    return colorsys.rgb_to_hsv(*to_rgb(c))[0] * 360


def test_joint_colours_never_look_like_the_failure_red():
    fail = to_rgb(plots._FAIL)
    assert len(set(plots._JOINT_COLORS)) == 6
    for c in plots._JOINT_COLORS:
        rgb = to_rgb(c)
        dist = sum((a - b) ** 2 for a, b in zip(rgb, fail)) ** 0.5
        hue_gap = min(abs(_hue_deg(c) - _hue_deg(plots._FAIL)), 360 - abs(_hue_deg(c) - _hue_deg(plots._FAIL)))
        saturated = colorsys.rgb_to_hsv(*rgb)[1] > 0.5
        assert dist > 0.35 and (hue_gap > 25 or not saturated), f"joint colour {c} is close to the failure red"
