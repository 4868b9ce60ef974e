"""The PyBullet GUI: refused with a message where there is no display (PyBullet would end the process), and
framed on the table with the debug panes closed where there is one."""
import pytest

from twin import SceneDescription
from twin.errors import ConfigError
from twin.gui import camera_for, connect_gui, display_problem


def test_no_display_is_a_config_error_not_a_dead_process(monkeypatch):
    from twin import TwinRobot

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    with pytest.raises(ConfigError, match="needs a display: DISPLAY is not set") as e:
        TwinRobot("nominal", gui=True)  # refused before PyBullet starts (it would end the process)
    assert e.value.key == "gui"
    with pytest.raises(ConfigError, match="needs a display") as e:
        connect_gui(_RecordingBullet(), SceneDescription())  # and by the GUI connect itself
    assert e.value.key == "gui"


def test_what_counts_as_a_display(monkeypatch, tmp_path):
    monkeypatch.setattr("sys.platform", "linux")
    assert display_problem({}) == "DISPLAY is not set"
    assert display_problem({"WAYLAND_DISPLAY": "wayland-0"}) is None
    assert "no X server socket /tmp/.X11-unix/X9999" in display_problem({"DISPLAY": ":9999"})
    assert display_problem({"DISPLAY": "remote.host:0"}) is None  # left to PyBullet
    monkeypatch.setattr("sys.platform", "darwin")
    assert display_problem({}) is None


def test_the_camera_frames_the_scene_and_backs_off_for_a_bigger_table():
    s = SceneDescription()
    cam = camera_for(s)
    x, y, _ = cam["cameraTargetPosition"]
    assert abs(x) < s.table_size[0] / 2 and abs(y) < s.table_size[1] / 2
    assert 0.5 < cam["cameraDistance"] < 2.0  # not PyBullet's default 5 m away
    bigger = [camera_for(s.replace(table_size=(w, w)))["cameraDistance"] for w in (0.8, 1.2, 2.0)]
    assert bigger == sorted(bigger) and bigger[0] < bigger[-1]


class _RecordingBullet:
    """The part of the pybullet module connect_gui calls, recording the calls (no window opens)."""
    GUI, COV_ENABLE_GUI, COV_ENABLE_SEGMENTATION_MARK_PREVIEW = 1, 10, 11
    COV_ENABLE_DEPTH_BUFFER_PREVIEW, COV_ENABLE_RGB_BUFFER_PREVIEW = 12, 13

    def __init__(self):
        self.calls = []

    def connect(self, mode):
        self.calls.append(("connect", mode))
        return 3

    def configureDebugVisualizer(self, flag, value, physicsClientId):
        self.calls.append(("configure", flag, value, physicsClientId))

    def resetDebugVisualizerCamera(self, physicsClientId, **camera):
        self.calls.append(("camera", camera, physicsClientId))


def test_with_a_display_the_panes_close_and_the_camera_is_set(monkeypatch):
    monkeypatch.setenv("DISPLAY", "remote.host:0")  # a display that needs no local X socket
    fake = _RecordingBullet()
    assert connect_gui(fake, SceneDescription()) == 3
    assert fake.calls[0] == ("connect", fake.GUI)
    assert ("configure", fake.COV_ENABLE_GUI, 0, 3) in fake.calls
    assert fake.calls[-1] == ("camera", camera_for(SceneDescription()), 3)
