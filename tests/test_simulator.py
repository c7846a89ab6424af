"""labelprop.simulator and labelprop-simulate: files, geometry, determinism, bad input.

Most checks use a reduced-column ``hdl64`` (the properties checked do not
depend on the column count) so the file runs in well under a minute on 2 cores.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from labelprop.datasets.semantickitti import SemanticKittiDataset
from labelprop.errors import ConfigError, DataError
from labelprop.labelsets import load_label_set
from labelprop.simulator import SceneConfig, ShapeBuilder, Simulator, cast, load_sensor, sensor_names, simulate_sequence
from labelprop.simulator.world import KERB

from conftest import run_in_process

ROAD_LEVEL = (40, 44, 60)  # road, parking, lane marking: the low ground level


def small(name: str = "hdl64", columns: int = 360):
    return dataclasses.replace(load_sensor(name), columns=columns)


def test_presets_load_and_match_the_issue():
    assert {"hdl64", "sk32", "hdl32", "pandar64", "solid_state"} <= set(sensor_names())
    from labelprop.simulator.sensors import beam_elevations, make_rays

    hdl64 = load_sensor("hdl64")
    el = beam_elevations(hdl64)
    assert len(el) == 64 and el.max() == pytest.approx(2.0) and el.min() == pytest.approx(-24.9)
    assert hdl64.columns >= 2000 and hdl64.mount[2] == pytest.approx(1.73)
    sk32 = load_sensor("sk32")
    assert sk32.ring_stride == 2 and sk32.key == hdl64.key and len(make_rays(sk32)) == 32 * sk32.columns
    hdl32 = beam_elevations(load_sensor("hdl32"))
    assert len(hdl32) == 32 and np.allclose(np.diff(hdl32), -1.333, atol=0.01)
    pandar = np.diff(beam_elevations(load_sensor("pandar64")))
    assert len(pandar) == 63 and abs(pandar).min() < 0.2 < 1.5 < abs(pandar).max()  # dense near the horizon
    ss = make_rays(load_sensor("solid_state"))
    assert np.degrees(np.ptp(ss.azimuth)) == pytest.approx(60, abs=1) and ss.directions[:, 0].min() > 0
    assert np.degrees(np.ptp(ss.elevation)) == pytest.approx(20, abs=1)
    intens = {load_sensor(n).intensity for n in sensor_names()}
    assert len(intens) == len(sensor_names()) - 1  # every sensor but sk32 (= hdl64) has its own model


def test_hydra_composes_the_same_sensor_as_the_api():
    from hydra import compose, initialize_config_module
    from omegaconf import OmegaConf

    from labelprop.simulator import SensorConfig

    with initialize_config_module(version_base="1.3", config_module="labelprop.conf"):
        cfg = compose("simulate", overrides=["sensor=sk32", "scene.seed=3"])
    assert SensorConfig.from_dict(OmegaConf.to_container(cfg.sensor)) == load_sensor("sk32")
    assert SceneConfig.from_dict(OmegaConf.to_container(cfg.scene)).seed == 3


def test_files_round_trip_through_the_reader(tmp_path):
    sensor = small()
    seq = simulate_sequence(tmp_path, sensor, scene_seed=1, frames=3, sequence="04")
    assert seq == tmp_path / "sequences" / "04"
    ds = SemanticKittiDataset(str(tmp_path), ["04"])
    assert ds.frame_ids("04") == [0, 1, 2]
    sim = Simulator(sensor, 1)
    world0 = np.linalg.inv(sim.vehicle_pose(0.0))
    for f in range(3):
        scan = ds.read("04", f)
        fr = sim.render(f)
        assert len(scan) == len(fr) == len(scan.raw_labels) == len(scan.timestamps) > 1000
        np.testing.assert_array_equal(scan.points, fr.points)
        np.testing.assert_array_equal(scan.intensity, fr.intensity)
        np.testing.assert_array_equal(scan.raw_labels, fr.labels)
        np.testing.assert_allclose(scan.timestamps, fr.times, atol=1e-7)
        assert 0 <= scan.timestamps.min() and scan.timestamps.max() < sensor.sweep_period
        np.testing.assert_allclose(scan.pose, world0 @ fr.pose, atol=1e-6)
        assert (scan.labels >= 0).all()  # every raw id written is a known SemanticKITTI id
    np.testing.assert_allclose(ds.poses("04")[1][:3, 3] - ds.poses("04")[0][:3, 3], [1.0, 0, 0], atol=1e-6)


def test_every_class_appears_in_the_default_100_frame_drive():
    """All 19 classes are *rendered* in the default 100-frame drive (seed 0, 10 m/s).

    Rendering 100 full hdl64 scans takes ~45 s, so the drive is rendered with a
    hdl64 of 256 columns (same beams, 8x fewer rays: ~0.07 s a scan); with fewer
    rays a class can only disappear, never appear, so this is the stricter check.
    Instance ids are also checked: every thing point has one, and one instance id
    never carries two classes.
    """
    labels = load_label_set("semantickitti")
    sim = Simulator(small(columns=256), 0)
    seen = np.zeros(labels.num_classes, bool)
    for f in range(100):
        fr = sim.render(f)
        train = labels.to_train(fr.semantic)
        assert (train >= 0).all()
        seen[np.unique(train)] = True
        thing = np.isin(fr.semantic, [10, 11, 15, 18, 20, 30, 31, 32, 252, 253, 254, 255, 258, 259])
        assert (fr.instance[thing] > 0).all()
        pairs = np.unique(np.stack([fr.instance[fr.instance > 0], fr.semantic[fr.instance > 0]]), axis=1)
        assert len(np.unique(pairs[0])) == pairs.shape[1]
    missing = [labels.classes[i] for i in np.flatnonzero(~seen)]
    assert not missing, f"classes never rendered: {missing}"


def test_ground_points_lie_on_the_ground_within_the_noise():
    sim = Simulator(small(columns=720), 2)
    fr = sim.render(5)
    z_world = fr.points[:, 2] + sim.sensor.mount[2]  # no roll/pitch: world z is sensor z + mount height
    low = np.isin(fr.semantic, ROAD_LEVEL)
    assert low.sum() > 5000
    assert np.abs(z_world[low]).max() < 5 * sim.sensor.range_noise
    raised = np.isin(fr.semantic, (48, 72, 49))
    assert raised.sum() > 500
    # Kerb faces are labelled sidewalk and lie between the levels; the top surfaces sit at the kerb height.
    assert z_world[raised].min() > -0.1 and z_world[raised].max() < KERB + 0.1
    assert np.median(z_world[raised]) == pytest.approx(KERB, abs=0.02)


def test_a_ray_hits_the_nearest_surface():
    b = ShapeBuilder()
    b.box((10, 0, 0), (0.5, 1, 1), 0.3, 50, 1, 0.5)  # near box
    b.box((20, 0, 0), (0.5, 3, 3), 0.0, 51, 2, 0.5)  # far, larger box behind it
    b.cylinder(0, 10, -1, 1, 1.0, 80, 3, 0.5)
    b.ellipsoid((0, -10, 0), (2, 2, 1), 0.0, 70, 4, 0.5)
    shapes = b.build()
    dirs = np.array([[1, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [-1, 0, 0]], np.float64)
    origins = np.zeros_like(dirs)
    origins[1, 1] = 2.0  # passes beside the near box, into the far one
    hits = cast(origins, dirs, np.zeros(len(dirs)), shapes, np.zeros(3))
    assert hits.shape.tolist() == [0, 1, 2, 3, -1]
    np.testing.assert_allclose(hits.t[[1, 2, 3]], [19.5, 9.0, 8.0])
    assert np.isinf(hits.t[4])
    # Without the near box the first ray reaches the far one.
    hits = cast(origins, dirs, np.zeros(len(dirs)), shapes.subset(np.arange(1, 4)), np.zeros(3))
    assert hits.shape[0] == 0 and hits.t[0] == pytest.approx(19.5)


def test_culling_gives_the_same_hits_as_testing_every_pair():
    rng = np.random.default_rng(0)
    b = ShapeBuilder()
    for _ in range(60):
        kind = rng.integers(3)
        c = (rng.uniform(-30, 30), rng.uniform(-30, 30), rng.uniform(-1, 3))
        size = tuple(rng.uniform(0.2, 4, 3))
        b.add(int(kind), c, size, float(rng.uniform(-3, 3)), 50, 1, 0.5, tuple(rng.uniform(-5, 5, 2)) + (0.0,))
    shapes = b.build()
    dirs = rng.standard_normal((4000, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    origins = rng.uniform(-0.5, 0.5, (4000, 3))
    times = rng.uniform(0, 0.1, 4000)
    culled = cast(origins, dirs, times, shapes, np.zeros(3), origin_spread=0.9)
    brute = cast(origins, dirs, times, shapes, np.zeros(3), origin_spread=0.9, n_az=1, el_step=np.pi)
    np.testing.assert_array_equal(culled.shape, brute.shape)
    np.testing.assert_allclose(culled.t, brute.t)


def test_movers_move_by_speed_times_frame_interval():
    sim = Simulator(small(columns=720), 0, motion=False)
    dt = 1 / sim.rate_hz
    s0 = sim.start + 3 * sim.speed * dt
    _, before = sim.world.movers(3 * dt, s0 - 100, s0 + 100)
    _, after = sim.world.movers(4 * dt, s0 - 100, s0 + 100)
    moved = {m.instance: m for m in after}
    pairs = [(m, moved[m.instance]) for m in before if m.instance in moved]
    assert len(pairs) > 10
    for a, b in pairs:
        step = np.linalg.norm(b.position - a.position)
        assert step == pytest.approx(np.linalg.norm(a.velocity) * dt, rel=0.05, abs=0.01)
    # In the rendered scans, a moving car's points move with it (the centroid up to viewpoint effects).
    f0, f1 = sim.render(3), sim.render(4)

    def world_points(fr):
        return fr.points.astype(np.float64) @ fr.pose[:3, :3].T + fr.pose[:3, 3]

    cars = [m for m, _ in pairs if m.semantic == 252]
    checked = 0
    for m in cars:
        sel0, sel1 = f0.instance == m.instance, f1.instance == m.instance
        if sel0.sum() < 50 or sel1.sum() < 50:
            continue
        c0 = world_points(f0)[sel0].mean(axis=0)
        c1 = world_points(f1)[sel1].mean(axis=0)
        assert np.linalg.norm(c1 - c0) == pytest.approx(np.linalg.norm(m.velocity) * dt, abs=0.4)
        checked += 1
    assert checked >= 1


def test_sk32_is_hdl64_with_every_other_ring():
    hdl64 = Simulator(small("hdl64", 512), 4).render(7)
    sk32 = Simulator(small("sk32", 512), 4).render(7)
    keep = hdl64.ring % 2 == 0
    np.testing.assert_array_equal(sk32.points, hdl64.points[keep])
    np.testing.assert_array_equal(sk32.labels, hdl64.labels[keep])
    np.testing.assert_array_equal(sk32.intensity, hdl64.intensity[keep])
    np.testing.assert_array_equal(sk32.times, hdl64.times[keep])


def test_same_seed_same_bytes_and_same_drive_for_every_sensor(tmp_path):
    for run in ("a", "b"):
        simulate_sequence(tmp_path / run, small(), scene_seed=5, frames=2)
    for name in ("velodyne/000001.bin", "labels/000001.label", "point_times/000000.bin", "poses.txt", "calib.txt",
                 "times.txt"):
        a = (tmp_path / "a/sequences/00" / name).read_bytes()
        assert a == (tmp_path / "b/sequences/00" / name).read_bytes(), name
    # A longer sequence of the same seed starts with the same bytes (the world does not depend on its length).
    simulate_sequence(tmp_path / "long", small(), scene_seed=5, frames=3)
    for name in ("velodyne/000001.bin", "labels/000001.label"):
        assert (tmp_path / "long/sequences/00" / name).read_bytes() == (tmp_path / "a/sequences/00" / name).read_bytes()
    other = (tmp_path / "c")
    simulate_sequence(other, small(columns=720), scene_seed=6, frames=1)
    assert (other / "sequences/00/velodyne/000000.bin").read_bytes() != \
        (tmp_path / "a/sequences/00/velodyne/000000.bin").read_bytes()
    # Same seed, other sensors: the same vehicle trajectory (poses differ only by the mount).
    sims = [Simulator(n, 5) for n in ("hdl64", "solid_state", "hdl32")]
    for t in (0.0, 0.7, 3.3):
        ref = sims[0].vehicle_pose(t)
        for sim in sims[1:]:
            np.testing.assert_allclose(sim.vehicle_pose(t), ref)
            mount = np.eye(4)
            mount[:3, 3] = sim.sensor.mount
            np.testing.assert_allclose(sim.sensor_pose(t), ref @ mount)


def test_hdl64_and_solid_state_sequences_of_the_same_drive(tmp_path):
    a = simulate_sequence(tmp_path, small(), scene_seed=0, frames=2, sequence="00")
    b = simulate_sequence(tmp_path, "solid_state", scene_seed=0, frames=2, sequence="01")
    ds = SemanticKittiDataset(str(tmp_path), ["00", "01"])
    pa, pb = ds.poses("00"), ds.poses("01")
    np.testing.assert_allclose(pb[:, :3, 3] - pa[:, :3, 3], [[1.5, 0, 1.6 - 1.73]] * 2, atol=1e-6)
    scan = ds.read("01", 1)
    assert len(scan) > 20000 and (scan.points[:, 0] > 0).all()  # front-facing
    assert a.parent == b.parent


def test_motion_during_the_sweep_is_a_switch_and_deskewing_fixes_it():
    """With motion on, points are in the sensor frame at their firing time: mapped to the world with
    the sweep-start pose they miss the buildings by up to the ~1 m driven during the sweep; mapped with
    the pose at each point's timestamp (deskewed) they lie on the building boxes within the noise."""
    sensor = small(columns=1024)
    moving, still = Simulator(sensor, 3, motion=True), Simulator(sensor, 3, motion=False)
    fm, fs = moving.render(12), still.render(12)
    assert not np.array_equal(fm.points, fs.points)
    assert fs.times.max() > 0.09  # timestamps are written either way
    sel = fm.semantic == 50
    pts = fm.points[sel].astype(np.float64)
    assert len(pts) > 2000
    poses = np.stack([moving.sensor_pose(fm.stamp + t) for t in fm.times[sel].astype(np.float64)])
    deskewed = np.einsum("nij,nj->ni", poses[:, :3, :3], pts) + poses[:, :3, 3]
    naive = pts @ fm.pose[:3, :3].T + fm.pose[:3, 3]
    s0 = float(moving.route_position(fm.stamp))
    shapes = moving.world.statics(s0 - 200, s0 + 200)
    boxes = shapes.subset(np.flatnonzero(shapes.semantic == 50))

    def distance_to_buildings(p):
        rel = p[:, None, :] - boxes.center[None]
        c, s = np.cos(boxes.yaw)[None], np.sin(boxes.yaw)[None]
        local = np.stack([c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1], rel[..., 2]], -1)
        q = np.abs(local) - boxes.size[None]
        sdf = np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)
        return np.abs(sdf).min(axis=1)

    assert np.percentile(distance_to_buildings(deskewed), 99) < 5 * sensor.range_noise
    assert np.percentile(distance_to_buildings(naive), 99) > 0.3


def test_memory_stays_flat_over_a_1000_frame_drive():
    """Only tiles near the ego exist: the tile cache and the primitive count stay bounded over 10 km."""
    sim = Simulator("hdl64", 0)
    reach = 1.3 * sim.sensor.max_range + 20
    tiles, prims = [], []
    for f in range(0, 1000, 10):
        s = float(sim.route_position(f / sim.rate_hz))
        sim.world.route.ensure(s + 300)
        shapes = sim.world.statics(s - reach, s + reach)
        movers, _ = sim.world.movers(f / sim.rate_hz, s - reach, s + reach)
        tiles.append(sim.world.cached_tiles)
        prims.append(len(shapes) + len(movers))
    assert max(tiles) <= 2 * (2 * reach / 40 + 2) + 3 * 2 * 2 * 3
    assert max(prims) < 4 * np.median(prims)


def test_python_api_rejects_bad_input(tmp_path):
    with pytest.raises(ConfigError, match="positive"):
        simulate_sequence(tmp_path, small(), frames=0)
    with pytest.raises(ConfigError, match="unknown sensor 'nope'"):
        simulate_sequence(tmp_path, "nope", frames=1)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(DataError, match="cannot write"):
        simulate_sequence(blocker, small(), frames=1)


def _cli(tmp_path, *args):
    exe = Path(sys.executable).with_name("labelprop-simulate")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "labelprop.apps.simulate"]
    env = dict(os.environ, HYDRA_FULL_ERROR="0")
    return subprocess.run(cmd + list(args) + ["hydra.run.dir=" + str(tmp_path / "run")], cwd=tmp_path,
                          capture_output=True, text=True, env=env, timeout=120)


@pytest.mark.parametrize("args, message", [
    (["sensor=xyz"], "unknown sensor 'xyz'"),
    (["frames=0"], "frames must be a positive integer"),
    (["frames=-4"], "frames must be a positive integer"),
    (["frames=1", "out=blocker/sub"], "cannot write"),
])
def test_cli_bad_input_gives_one_error_line(tmp_path, args, message):
    (tmp_path / "blocker").write_text("a file, not a folder")
    res = _cli(tmp_path, *args)
    assert res.returncode != 0
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and message in lines[0], res.stderr


def test_cli_writes_a_readable_sequence(tmp_path, monkeypatch, capsys):
    # labelprop-simulate's main in this process (the error cases above start the script itself)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("HYDRA_FULL_ERROR", "0")
    res = run_in_process(["labelprop-simulate", "sensor=solid_state", "frames=2", "out=sim", "progress=false",
                          "sensor.columns=100", "sensor.rows=40", f"hydra.run.dir={tmp_path / 'run'}"],
                         monkeypatch, capsys)
    assert res.returncode == 0, res.stderr
    scan = SemanticKittiDataset(str(tmp_path / "sim"), ["00"]).read("00", 1)
    assert len(scan) > 1000 and len(scan.raw_labels) == len(scan)
