"""``mobitasc view``: the run folder read back, the command's input errors, and the replay in a real browser.

The run folder is written here with the bag writer and the URDF's TF tree (what a run writes,
without its minutes of simulation): the base parked, the arm still, one can standing on the
plate, so the truth of every pose is known.
"""

from __future__ import annotations

import importlib.util
import json
import math
import pathlib
import socket

import numpy as np
import pytest

from mobitasc.cli import main as cli
from mobitasc.errors import LogFormatError
from mobitasc.experiments.replay_run import read_run
from mobitasc.io.logs.bag import McapLogWriter
from mobitasc.io.logs.tf_tree import TfTree, quaternion_multiply, quaternion_rotate
from mobitasc.robots import ARM_JOINTS, BASE_JOINTS, load_arrangement
from tests.conftest import ARM_HOME, BASE_NOMINAL

ROOT = pathlib.Path(__file__).resolve().parents[2]
OFFSET = 1.8e9  # s: wall-clock stamps, as a run writes by default
DURATION = 2.0  # s
STATES = ["pick_approach", "transport", "transport", "done"]  # the repeat is no change of state
CAN_RADIUS, CAN_HEIGHT = 0.04, 0.1


def _compose(edges, frame: str) -> tuple[np.ndarray, tuple]:
    """The frame's pose in ``world`` from {child: (parent, translation, rotation)}."""
    position, rotation = np.zeros(3), (0.0, 0.0, 0.0, 1.0)
    while frame != "world":
        parent, translation, edge_rotation = edges[frame]
        position = np.asarray(translation) + quaternion_rotate(edge_rotation, position)
        rotation = quaternion_multiply(edge_rotation, rotation)
        frame = parent
    return position, rotation


def write_run(out: pathlib.Path) -> dict:
    """A run folder (rosbag/, metrics.json); returns what it holds: the plate's pose, the can, the states."""
    urdf = load_arrangement("arm_fixed").urdf  # the default scenario's robot
    tree = TfTree(urdf)
    arm, base = tree.joint_transforms(ARM_JOINTS), tree.joint_transforms(BASE_JOINTS)
    edges = {child: (parent, xyz, q) for parent, child, xyz, q in tree.static_transforms()}
    edges |= {child: (parent, xyz, q) for parent, child, xyz, q in base(BASE_NOMINAL) + arm(ARM_HOME)}
    plate, plate_rotation = _compose(edges, "plate")
    can = plate + quaternion_rotate(plate_rotation, (0.0, 0.0, 0.008 + CAN_HEIGHT / 2))  # on the plate's floor
    true_base = BASE_NOMINAL + (0.02, -0.01, 0.0)
    with McapLogWriter(out / "rosbag", time_offset=OFFSET) as writer:
        writer.write_string(0.0, urdf, topic="/robot_description")
        writer.write_tf(0.0, tree.static_transforms(), static=True)
        for k, t in enumerate(np.arange(0.0, DURATION + 1e-9, 0.1)):
            writer.write_tf(t, arm(ARM_HOME + 0.01 * k))
            writer.write_tf(t, base(BASE_NOMINAL))
            writer.write_planar_odometry(t, BASE_NOMINAL, np.eye(3) * 1e-4, frame_id="odom")
            yaw = true_base[2]
            writer.write_pose(
                t, (*true_base[:2], 0.0), (0, 0, math.sin(yaw / 2), math.cos(yaw / 2)), "odom", topic="/truth/base_pose"
            )
            writer.write_wrench(t, (0.0, 0.0, -10.0 * k, 0.0, 0.0, 0.0), "plate")
            writer.write_cylinders(
                t,
                [(0, can, plate_rotation, CAN_RADIUS, CAN_HEIGHT)],
                "world",
                topic="/truth/cans",
                ns="cans",
                color=(1, 0.5, 0, 1),
            )
            if k % 5 == 0 and k // 5 < len(STATES):
                writer.write_string(t, STATES[k // 5], topic="/state")
    metrics = {
        "outcome": "ok",
        "cans_placed": 1,
        "cans_total": 1,
        "cans": [{"can": 0, "placed": True, "placement_error_mm": 0.5, "peak_force_n": 9.0}],
    }
    (out / "metrics.json").write_text(json.dumps(metrics))
    return {"plate": plate, "can": can, "true_base": true_base, "metrics": metrics, "arm": arm}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    return out, write_run(out)


def test_read_run_gives_back_the_bag_on_the_run_clock(run):
    out, truth = run
    replay = read_run(out)
    assert replay.path("plate") == "world/odom/base_x_link/base_y_link/base_link/base_top/shelf_mount/ft_body/plate"
    assert replay.path("tcp_l").startswith("world/yumi_body/link_1_l/")
    assert replay.duration == pytest.approx(DURATION, abs=1e-9)  # the wall-clock offset is gone
    link_1 = replay.edges["link_1_l"]
    assert not link_1.static and link_1.times[0] == 0.0 and len(link_1.times) == 21
    expected = truth["arm"](ARM_HOME + 0.01 * 20)[0]
    np.testing.assert_allclose(link_1.rotations[-1], expected[3], atol=1e-12)
    assert replay.edges["plate"].static
    assert [name for _, name in replay.states] == ["pick_approach", "transport", "done"]
    assert [t for t, _ in replay.states] == pytest.approx([0.0, 0.5, 1.5])
    _, wrenches = replay.ft
    np.testing.assert_allclose(wrenches[:, 2], -10.0 * np.arange(21))
    np.testing.assert_allclose(replay.true_base[1][-1], truth["true_base"], atol=1e-12)
    np.testing.assert_allclose(replay.base[1][0], BASE_NOMINAL, atol=1e-12)
    t, cans = replay.cans[-1]
    assert t == pytest.approx(DURATION)
    np.testing.assert_allclose(cans[0, :3], truth["can"], atol=1e-12)
    np.testing.assert_allclose(cans[0, 7:], (CAN_RADIUS, CAN_HEIGHT), atol=1e-12)
    assert replay.metrics == truth["metrics"]


def test_a_folder_without_a_bag_is_refused(tmp_path, capsys):
    with pytest.raises(LogFormatError, match="rosbag/metadata.yaml"):
        read_run(tmp_path)
    assert cli(["view", str(tmp_path), "--no-serve"]) == 2
    assert "no rosbag/metadata.yaml" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--port", "0"], "--port 0: a TCP port is 1 to 65535"),
        (["--port", "9877"], "need two ports"),
        (["--rrd", "/nonexistent/r.rrd"], "its folder /nonexistent does not exist"),
    ],
)
def test_bad_arguments_are_refused(tmp_path, capsys, args, message):
    assert cli(["view", str(tmp_path), *args]) == 2
    assert message in capsys.readouterr().err


def test_a_port_in_use_is_refused(tmp_path, capsys):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert cli(["view", str(tmp_path), "--port", str(port)]) == 2
    assert f"--port {port}: cannot listen on it" in capsys.readouterr().err


def test_no_serve_writes_the_recording_and_returns(run, tmp_path):
    pytest.importorskip("rerun", reason="the replay extra (rerun-sdk) is not installed")
    out, _ = run
    rrd = tmp_path / "r.rrd"
    assert cli(["view", str(out), "--no-serve", "--rrd", str(rrd)]) == 0
    assert rrd.read_bytes()[:4] == b"RRF2"  # Rerun's file magic


def _browser_tool():
    """tools/replay_browser.py (headless Chromium over DevTools), or a skip naming what is missing."""
    pytest.importorskip("rerun", reason="the replay extra (rerun-sdk) is not installed")
    pytest.importorskip("websockets", reason="websockets (the test extra) is not installed")
    spec = importlib.util.spec_from_file_location("replay_browser", ROOT / "tools" / "replay_browser.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    if tool.chromium() is None:
        pytest.skip("no chromium on PATH (Debian: apt-get install -y chromium; .ci/run installs it)")
    return tool


def _offline(error: str) -> bool:
    """A failed load from the internet (the viewer asks for a web font and its examples list): this machine is offline."""
    return "net::ERR_" in error and "127.0.0.1" not in error and "localhost" not in error


@pytest.mark.episode  # minutes: the viewer's wasm compiles and renders on the CPU
def test_the_replay_renders_the_robot_plate_and_can_in_headless_chromium(run, tmp_path):
    tool = _browser_tool()
    out, _ = run
    port, grpc_port = tool.free_port(), tool.free_port()
    with tool.serve(out, port, grpc_port) as server, tool.Page() as page:
        png = tool.render(page, port, grpc_port)
        errors = [e for e in page.console_errors if not _offline(e)]
    (tmp_path / "replay.png").write_bytes(png)  # for a failure's post-mortem
    assert server.returncode == 0  # SIGTERM ends the command cleanly
    for port_used in (port, grpc_port):  # and its viewer server with it
        with socket.socket() as s:
            s.bind(("127.0.0.1", port_used))
    assert errors == []
    found = tool.parts(png)
    assert {name: len(pixels) >= 30 for name, pixels in found.items()} == {"arm": True, "plate": True, "can": True}
    plate_min, plate_max = found["plate"].min(axis=0), found["plate"].max(axis=0)
    can_centre = found["can"].mean(axis=0)
    assert np.all(plate_min <= can_centre) and np.all(can_centre <= plate_max)  # the can stands on the plate
    arm_x = found["arm"][:, 0]
    assert arm_x.min() <= plate_max[0] and arm_x.max() >= plate_min[0]  # the TCP is over the plate
