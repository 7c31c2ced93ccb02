"""Injected faults: each acts on the delivered stream as configured (against the same seed without
it), the schema rejects bad values naming the field, the estimator survives and re-anchors, faulted
episodes end in a defined state, and a --faults all campaign reports crashes, unsafe and cans lost."""

import dataclasses
import json
import math

import numpy as np
import pytest

from mobitasc import cli
from mobitasc.estimation import BaseEstimator, EstimatorConfig
from mobitasc.estimation.synthetic import simulate
from mobitasc.experiments.campaign import read_records
from mobitasc.experiments.episode import run_episode
from mobitasc.experiments.scenario import ScenarioError, load_scenario
from mobitasc.interface import Command, Measurement
from mobitasc.io.egm.faults import LinkFaultInjector
from mobitasc.sim import SimConfig, SimRobot
from mobitasc.sim.faults import FAULT_KINDS, LINK_KINDS, FaultsConfig

WINDOW = (0.5, 1.5)  # s, the faults' window in the stream tests
SECONDS = 2.5  # s simulated per stream


def stream(kind: str | None = None, seconds: float = SECONDS, **settings):
    """The world after ``seconds`` at rest, with ``kind`` on from WINDOW[0] for the window's length."""
    faults = FaultsConfig()
    if kind is not None:
        settings = {"duration": WINDOW[1] - WINDOW[0], **settings}
        fault = dataclasses.replace(getattr(faults, kind), enabled=True, trigger="time", start=WINDOW[0], **settings)
        faults = dataclasses.replace(faults, **{kind: fault})
    robot = SimRobot(SimConfig(path="random", faults=faults), seed=5)
    robot.start()
    wrenches = []
    for _ in range(round(seconds / robot.control_period)):
        robot.exchange(Command(qdot=np.zeros(7)))
        wrenches.append((robot.world.time, *robot.world.true_wrench))
    return robot.world, np.array(wrenches)


@pytest.fixture(scope="module")
def clean():
    return stream()


def readings(world, sensor: str) -> dict[float, Measurement]:
    return {m.t_capture: m for m in world.log if m.sensor == sensor}


def in_window(t: float) -> bool:
    return WINDOW[0] <= t < WINDOW[1]


def test_no_faults_by_default_and_one_kind_at_a_time():
    assert load_scenario().sim.faults.enabled() == ()
    only = FaultsConfig().only("encoder_slip")
    assert only.enabled() == ("encoder_slip",) and only.encoder_slip.magnitude == FaultsConfig().encoder_slip.magnitude
    assert load_scenario(overrides=["faults.ft_spike.enabled=true"]).sim.faults.enabled() == ("ft_spike",)


@pytest.mark.parametrize(
    "override, message",
    [
        (
            "faults.camera_dropout.duration=-1",
            "sim.faults.camera_dropout.duration: -1.0 is not allowed; expected a number in [0, 3600] s",
        ),
        (
            "faults.camera_dropout.magnitude=1.5",
            "sim.faults.camera_dropout.magnitude: 1.5 is not allowed; expected a number in [0, 1]",
        ),
        (
            "faults.camera_late.start=5000",
            "sim.faults.camera_late.start: 5000.0 is not allowed; expected a number in [0, 3600] s",
        ),
        (
            "faults.imu_bias_jump.gyro=2",
            "sim.faults.imu_bias_jump.gyro: 2.0 is not allowed; expected a number in [-1, 1] rad/s",
        ),
        (
            "faults.encoder_slip.magnitude=-1",
            "sim.faults.encoder_slip.magnitude: -1.0 is not allowed; expected a number in [-0.9, 2]",
        ),
        (
            "faults.non_finite.sensors=[imu,gps]",
            "sim.faults.non_finite.sensors: ['imu', 'gps'] must name some of imu, wheel, camera, ft",
        ),
        (
            "faults.ft_spike.probability=.nan",
            "sim.faults.ft_spike.probability: nan is not allowed; expected a number in [0, 1]",
        ),
        (
            "faults.contact_push.direction=[0,0,0]",
            "sim.faults.contact_push.direction: (0.0, 0.0, 0.0) must be a finite non-zero 3-vector",
        ),
        ("faults.contact_push.trigger=soon", "sim.faults.contact_push.trigger: 'soon' is not one of time, contact"),
        ("faults.encoder_slip.enabled=3", "sim.faults.encoder_slip.enabled: expected true or false, got 3"),
        ("faults.gps_jump.start=1", "sim.faults.gps_jump.start: unknown key 'gps_jump' under sim.faults"),
        (
            "faults.egm_packet_loss.magnitude=1.5",
            "sim.faults.egm_packet_loss.magnitude: 1.5 is not allowed; expected a number in [0, 1]",
        ),
        (
            "faults.egm_packet_loss.direction=up",
            "sim.faults.egm_packet_loss.direction: 'up' is not one of both, to_robot, to_controller",
        ),
        (
            "faults.egm_outage.duration=-0.2",
            "sim.faults.egm_outage.duration: -0.2 is not allowed; expected a number in [0, 3600] s",
        ),
        (
            "faults.egm_outage.start=.inf",
            "sim.faults.egm_outage.start: inf is not allowed; expected a number in [0, 3600] s",
        ),
    ],
)
def test_bad_values_are_rejected_naming_the_field(override, message):
    with pytest.raises(ScenarioError) as error:
        load_scenario(overrides=[override])
    assert str(error.value).startswith(message)


def test_link_faults_lose_their_window_and_direction_reproducibly():
    faults = FaultsConfig(
        egm_packet_loss=dataclasses.replace(FaultsConfig().egm_packet_loss, enabled=True, start=1.0),
        egm_outage=dataclasses.replace(FaultsConfig().egm_outage, enabled=True, start=3.0),
    )
    times = np.arange(0.0, 5.0, 0.004)

    def losses(seed):
        injector = LinkFaultInjector(faults, seed)
        injector.reset()
        return [
            [injector.lose(d, c, t, None) for t in times]
            for d, c in (("to_controller", "egm"), ("to_robot", "egm"), ("to_controller", "side"))
        ]

    (feedback, commands, side), again = losses(3), losses(3)
    assert [feedback, commands, side] == again and losses(4)[0] != feedback  # the seed decides
    outage = (times >= 3.0) & (times < 3.2)
    assert all(feedback[i] for i in np.flatnonzero(outage))  # the default cuts the feedback only
    assert not any(commands[i] == "egm_outage" for i in range(len(times)))
    assert [bool(k) for k in side] == list(outage)  # packet loss leaves the side channel alone
    assert not any(feedback[:250]) and not any(commands[:250])  # before its start
    for lost in (feedback, commands):
        rate = np.mean([k == "egm_packet_loss" for k, t in zip(lost, times) if t >= 1.0 and not 3.0 <= t < 3.2])
        assert 0.08 < rate < 0.12


def test_a_link_fault_needs_the_egm_link(capsys):
    assert cli.main(["run", "--link", "inproc", "--set", "faults.egm_outage.enabled=true"]) == 2
    assert "sim.faults.egm_outage: a link fault needs the egm link (--link egm)" in capsys.readouterr().err


def test_camera_dropout_loses_the_frames_of_its_window_only(clean):
    world, _ = stream("camera_dropout")
    before, after = readings(clean[0], "camera"), readings(world, "camera")
    lost = [t for t in before if in_window(t)]
    assert len(lost) >= 2 and not any(in_window(t) for t in after)
    assert world.injector.counts["camera_dropout"] == len(lost)
    for t, frame in after.items():  # every other frame as it was
        assert frame.t_arrival == before[t].t_arrival and np.array_equal(frame.values, before[t].values)


def test_late_frames_arrive_out_of_order_and_beyond_the_estimator_history(clean):
    world, _ = stream("camera_late", seconds=5.0, duration=3.0, magnitude=3.0)
    before = readings(stream(seconds=5.0)[0], "camera")
    frames = [m for m in world.log if m.sensor == "camera"]
    extra = {m.t_capture: m.t_arrival - before[m.t_capture].t_arrival for m in frames}
    assert all(0.0 <= v <= 3.0 for v in extra.values())
    assert all(v == 0.0 for t, v in extra.items() if not WINDOW[0] <= t < WINDOW[0] + 3.0)
    captures = [m.t_capture for m in frames]  # in arrival order
    assert captures != sorted(captures)  # out of order
    history = EstimatorConfig().history_s
    assert any(m.t_arrival - m.t_capture > history + 0.35 for m in frames)  # older than the buffer on arrival
    estimator = BaseEstimator(initial_pose=tuple(frames[0].values), initial_time=frames[0].t_capture)
    for m in world.log:
        if m.sensor != "ft":
            estimator.push(m)
    stats = estimator.stats
    assert stats.rejected["too_old"] >= 1 and stats.out_of_sequence >= 1
    assert np.isfinite(estimator.estimate(world.time).state).all()


def test_imu_bias_jump_and_encoder_slip_change_their_window_only(clean):
    imu, _ = stream("imu_bias_jump", magnitude=0.4, gyro=0.03)
    wheel, _ = stream("encoder_slip", magnitude=0.5)
    for world, sensor, expect in ((imu, "imu", lambda v: v + (0.4, 0.4, 0.03)), (wheel, "wheel", lambda v: 1.5 * v)):
        before = readings(clean[0], sensor)
        after = readings(world, sensor)
        assert after.keys() == before.keys()
        for t, m in after.items():
            want = expect(before[t].values) if in_window(t) else before[t].values
            np.testing.assert_allclose(m.values, want, rtol=1e-12, atol=1e-12)
        assert world.injector.counts[(sensor == "imu" and "imu_bias_jump") or "encoder_slip"] == sum(
            map(in_window, before)
        )


def test_non_finite_readings_reach_the_controller_from_every_sensor_and_are_rejected(clean):
    world, _ = stream("non_finite", magnitude=1.0)
    bad = {sensor: 0 for sensor in ("imu", "wheel", "camera", "ft")}
    for m in world.log:
        assert np.isfinite(m.values).all() != in_window(m.t_capture)
        if in_window(m.t_capture):
            assert np.count_nonzero(~np.isfinite(m.values)) == 1
            bad[m.sensor] += 1
    assert all(n > 0 for n in bad.values()), bad
    assert sum(bad.values()) == world.injector.counts["non_finite"]
    # The estimator rejects each, and the estimate stays finite.
    frames = [m for m in clean[0].log if m.sensor == "camera"]
    estimator = BaseEstimator(initial_pose=tuple(frames[0].values), initial_time=0.0)
    for m in world.log:
        if m.sensor != "ft":
            estimator.push(m)
    assert estimator.stats.rejected["non_finite"] == bad["imu"] + bad["wheel"] + bad["camera"]
    assert np.isfinite(estimator.estimate(world.time).state).all()


def test_ft_spikes_add_the_magnitude_to_one_force_axis(clean):
    world, _ = stream("ft_spike", magnitude=30.0, probability=0.2)
    before, after = readings(clean[0], "ft"), readings(world, "ft")
    spikes = 0
    for t, m in after.items():
        delta = m.values - before[t].values
        if np.any(delta):
            assert in_window(t)
            assert np.count_nonzero(delta) == 1 and np.count_nonzero(delta[:3]) == 1
            assert abs(np.abs(delta).max() - 30.0) < 1e-9
            spikes += 1
    assert 25 <= spikes <= 75 and spikes == world.injector.counts["ft_spike"]  # 250 readings at 0.2


def test_the_push_is_a_real_force_on_the_plate_sensor(clean):
    world, wrench = stream("contact_push", magnitude=40.0, direction=(0.0, 0.0, -1.0))
    delta = wrench[:, 1:4] - clean[1][:, 1:4]
    t = wrench[:, 0]
    # The push set at the end of a period acts in the next one.
    pushed = (t > WINDOW[0] + 0.01) & (t < WINDOW[1])
    np.testing.assert_allclose(delta[pushed], np.tile([0.0, 0.0, -40.0], (pushed.sum(), 1)), atol=0.05)
    assert np.abs(delta[(t < WINDOW[0]) | (t > WINDOW[1] + 0.01)]).max() < 0.05
    assert not world.data.xfrc_applied.any()


def test_estimator_reanchors_after_an_imu_bias_jump_and_a_camera_jump():
    config = EstimatorConfig()
    log = simulate(config, 8.0, np.random.default_rng(3))
    jumped = []
    for m in log.measurements:
        if m.sensor == "imu" and m.t_capture >= 2.0:
            m = dataclasses.replace(m, values=m.values + (0.5, 0.5, 0.02))
        if m.sensor == "camera" and m.t_capture >= 3.0:  # the base was carried 20 cm: the camera says so
            m = dataclasses.replace(m, values=m.values + (0.2, 0.0, 0.0))
        jumped.append(m)
    estimator = BaseEstimator(config, "replay")
    for m in jumped:
        estimator.push(m)
    stats = estimator.stats
    assert stats.reanchored.get("imu", 0) >= 1 and stats.reanchored.get("camera", 0) >= 1
    assert stats.rejected["gated"] < 120  # 1 s of IMU samples and a few frames, then each is taken back
    state = estimator.estimate(estimator.time)
    truth = log.truth_at(state.t)
    assert abs(state.state[0] - truth[0] - 0.2) < 0.03  # follows the camera again
    np.testing.assert_allclose(state.state[[6, 7]] - truth[[6, 7]], (0.5, 0.5), atol=0.05)  # the bias learnt
    # Without re-anchoring (relock_s 60) both stay gated to the end.
    stuck = BaseEstimator(dataclasses.replace(config, relock_s=60.0), "replay")
    for m in jumped:
        stuck.push(m)
    assert not stuck.stats.reanchored and stuck.stats.rejected["gated"] > 300


ONE_CAN = ["cans.count=1", "time_limit=40"]


@pytest.mark.episode
def test_a_push_during_contact_stops_and_retracts_holding_the_can():
    metrics = run_episode(load_scenario(overrides=ONE_CAN + ["faults.contact_push.enabled=true"]))
    assert metrics["outcome"].startswith("force") and "above the safety limit 25.0 N" in metrics["outcome"]
    assert metrics["transitions"][-1][1] == "safe_hold"
    assert metrics["injected_faults"]["contact_push"] > 0
    assert not metrics["unsafe"] and metrics["max_true_force_n"] < 25.0 and metrics["cans_lost"] == 0


@pytest.mark.episode
def test_a_camera_dropout_in_contact_degrades_and_recovers():
    metrics = run_episode(load_scenario(overrides=ONE_CAN + ["faults.camera_dropout.enabled=true"]))
    assert metrics["injected_faults"]["camera_dropout"] >= 10  # 5 s at 3 Hz, less the usual dropouts
    assert metrics["outcome"] == "ok" and not metrics["unsafe"] and metrics["cans_lost"] == 0


@pytest.mark.episode
def test_non_finite_readings_on_every_sensor_do_not_crash_an_episode():
    overrides = [
        "cans.count=1",
        "time_limit=8",
        "faults.non_finite.enabled=true",
        "faults.non_finite.start=0",
        "faults.non_finite.magnitude=0.2",
    ]
    metrics = run_episode(load_scenario(overrides=overrides))
    # One F/T reading in five is lost: five in a row come within seconds, and the strategy stops safely.
    assert metrics["outcome"] == "F/T reading lost for 5 cycles" and metrics["injected_faults"]["non_finite"] > 100
    assert metrics["estimator_rejections"] > 0 and not metrics["unsafe"]


@pytest.mark.episode
def test_an_egm_outage_stops_the_arm_and_the_session_resumes():
    metrics = run_episode(load_scenario(overrides=ONE_CAN + ["faults.egm_outage.enabled=true"]))
    assert metrics["link"] == "egm" and metrics["outcome"] == "ok" and metrics["cans_placed"] == 1
    server, link = metrics["egm"]["server"], metrics["egm"]["link"]
    # 0.2 s of feedback lost (50 cycles); the robot ran at zero velocity but for the first few,
    # the watchdog's reaction time (feedback three cycles overdue) and the zeros' way over.
    assert server["outage_cycles"] == 50 and server["outage_stopped_cycles"] >= 44
    assert link["watchdog_silence_fires"] >= 1 and metrics["watchdog_fires"] >= link["watchdog_silence_fires"]
    assert metrics["egm_datagrams_lost"] == {
        "lost_to_controller": 50,
        "lost_to_robot": 0,
        "side_lost": server["side_lost"],
    }
    assert metrics["injected_faults"]["egm_outage"] == 50 + server["side_lost"]
    assert server["ended_by"] == "stop_event" and not metrics["unsafe"] and metrics["cans_lost"] == 0


@pytest.mark.episode
def test_ten_percent_egm_packet_loss_still_places_the_can():
    metrics = run_episode(load_scenario(overrides=ONE_CAN + ["faults.egm_packet_loss.enabled=true"]))
    assert metrics["link"] == "egm" and metrics["outcome"] == "ok" and metrics["cans_placed"] == 1
    lost, cycles = metrics["egm_datagrams_lost"], metrics["egm"]["server"]["cycles"]
    assert 0.08 * cycles < lost["lost_to_controller"] < 0.12 * cycles and lost["lost_to_robot"] > 0.05 * cycles
    assert lost["side_lost"] == 0 and metrics["injected_faults"]["egm_packet_loss"] == sum(lost.values())
    assert not metrics["unsafe"] and metrics["cans_lost"] == 0


@pytest.mark.episode
def test_faults_all_campaign_counts_crashes_unsafe_and_lost_cans_per_kind(tmp_path, capsys):
    out = tmp_path / "faults"
    argv = [
        "campaign",
        "--faults",
        "all",
        "--episodes",
        str(len(FAULT_KINDS)),
        "--workers",
        "2",
        "--set",
        "cans.count=1",
        "--set",
        "time_limit=2",
        "--seed",
        "4",
        "--out",
        str(out),
        "--no-progress",
    ]
    assert cli.main(argv) == 0
    assert "crashes, unsafe" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["by_fault"]) == [*FAULT_KINDS, "total"]
    for kind in FAULT_KINDS:
        counts = summary["by_fault"][kind]
        assert counts["episodes"] == 1 and counts["crashes"] == 0
        assert {"unsafe", "cans_lost", "errors", "successes", "outcomes"} <= counts.keys()
    total = summary["by_fault"]["total"]
    assert total["episodes"] == len(FAULT_KINDS)
    assert (summary["crashes"], summary["unsafe"], summary["cans_lost"]) == (
        total["crashes"],
        total["unsafe"],
        total["cans_lost"],
    )
    records = read_records(out / "episodes.jsonl")
    for index, record in records.items():
        assert record["fault"] == FAULT_KINDS[index % len(FAULT_KINDS)]
        assert "max_true_force_n" in record and "joint_limit_hits" in record
        assert record["link"] == ("egm" if record["fault"] in LINK_KINDS else "inproc")
    assert json.loads((out / "campaign.json").read_text())["faults"] == list(FAULT_KINDS)
    assert (
        cli.main(["campaign", "--faults", "camera_dropout,gps", "--episodes", "1", "--out", str(tmp_path / "x")]) == 2
    )
    assert "faults: 'camera_dropout,gps' must name distinct kinds" in capsys.readouterr().err


def test_the_monitor_counts_joint_limit_hits_and_contact_forces():
    robot = SimRobot(SimConfig(path="none"), seed=1)
    robot.start()
    world = robot.world
    for _ in range(300):  # joint 2 driven into its lower limit (0.24 rad away)
        robot.exchange(Command(qdot=np.array([0, -1.0, 0, 0, 0, 0, 0])))
    metrics = world.safety.metrics(world, 25.0)
    assert metrics["joint_limit_hits"] == 1 and metrics["unsafe"]
    assert metrics["cans_lost"] == 0 and math.isfinite(metrics["max_true_force_n"])
