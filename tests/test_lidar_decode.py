"""RPLidar packet decoding, angle conventions and config, without a serial port."""

from __future__ import annotations

import math

import numpy as np
import pytest
import rplidar
import yaml

from drivers.lidar.emulator import encode_express, encode_standard
from drivers.lidar.rplidar_backend import (
    ExpressDecoder,
    Measures,
    RevolutionAssembler,
    RPLidarBackend,
    StandardDecoder,
    device_to_laser_angles,
)
from robotnav.config import DriverConfig
from robotnav.core.configschema import Context
from robotnav.core.errors import ConfigError


def _random_standard(rng, n):
    ang = rng.uniform(0, 360, n)
    dist = rng.uniform(150, 12000, n)
    q = rng.integers(0, 64, n)
    s = rng.random(n) < 0.05
    return ang, dist, q, s


def test_standard_decoder_agrees_with_the_library():
    rng = np.random.default_rng(1)
    ang, dist, q, s = _random_standard(rng, 500)
    raw = encode_standard(ang, dist, q, s)
    m, bad = StandardDecoder().feed(raw)
    assert not bad and len(m) == 500
    for i in range(0, 500, 7):
        new, quality, angle, distance = rplidar._process_scan(raw[5 * i:5 * i + 5])
        assert m.new_rev[i] == new
        assert m.angle_deg[i] == pytest.approx(angle)
        assert m.dist_mm[i] == pytest.approx(distance)
        assert m.valid[i] == (quality > 0 and distance > 0)
    assert np.allclose(m.angle_deg, ang, atol=1 / 64)
    assert np.allclose(m.dist_mm, dist, atol=0.13)


def test_standard_decoder_splits_packets_across_reads():
    rng = np.random.default_rng(2)
    raw = encode_standard(*_random_standard(rng, 40))
    dec = StandardDecoder()
    parts = [dec.feed(raw[a:b])[0] for a, b in ((0, 7), (7, 8), (8, 123), (123, 200))]
    got = np.concatenate([p.angle_deg for p in parts])
    whole, _ = StandardDecoder().feed(raw)
    assert np.array_equal(got, whole.angle_deg)


def test_standard_decoder_rejects_a_stray_byte():
    rng = np.random.default_rng(3)
    ang, dist, q, s = _random_standard(rng, 60)
    s[:] = False
    raw = encode_standard(ang, dist, q, s)
    # a flipped S bit (S == !S) is what the library calls "New scan flags mismatch"
    broken = bytearray(raw)
    broken[5 * 20] |= 0b11
    with pytest.raises(rplidar.RPLidarException, match="flags mismatch"):
        rplidar._process_scan(bytes(broken[100:105]))
    m, bad = StandardDecoder().feed(bytes(broken))
    assert bad and len(m) == 20  # the good prefix survives
    # one byte of garbage puts every following packet out of step: detected within a few packets
    m, bad = StandardDecoder().feed(raw[:50] + b"\x00" + raw[50:])
    assert bad and 10 <= len(m) < 20


def test_express_decoder_recovers_the_measured_angles():
    rng = np.random.default_rng(4)
    step = 360.0 * 10 / 4000
    packets, true_angles, dists = [], [], []
    start = 350.0
    for k in range(6):
        base = start + step * (np.arange(32) + 32 * k)
        dth = np.round(rng.uniform(-2, 2, 32) * 8) / 8
        d = rng.uniform(200, 8000, 32).round()
        packets.append(encode_express(float(np.mod(base[0], 360)), k == 0, d, dth))
        true_angles.append(np.mod(base - dth, 360))
        dists.append(d)
    raw = b"".join(packets)
    # the library parses the same capsules to the same distances and compensations
    lib = rplidar.ExpressPacket.from_string(packets[2])
    assert np.allclose(lib.distance, dists[2])
    m, bad = ExpressDecoder().feed(raw)
    assert not bad and len(m) == 5 * 32  # the last capsule waits for its successor
    expect = np.concatenate(true_angles[:5])
    err = np.abs((m.angle_deg - expect + 180) % 360 - 180)
    assert err.max() < 0.02
    assert np.allclose(m.dist_mm, np.concatenate(dists[:5]))
    # the head passed 0° once, between capsule 0 and 1
    assert np.count_nonzero(m.new_rev) == 1


def test_express_decoder_rejects_a_flipped_bit():
    d = np.full(32, 1000.0)
    pk = [encode_express(10.0 + 2.88 * i, i == 0, d, np.zeros(32)) for i in range(4)]
    broken = bytearray(b"".join(pk))
    broken[84 * 2 + 40] ^= 0x04
    with pytest.raises(ValueError, match="checksum"):
        rplidar.ExpressPacket.from_string(bytes(broken[168:252]))
    m, bad = ExpressDecoder().feed(bytes(broken))
    assert bad and len(m) == 32  # capsule 0 (its successor is good); 1 has no good successor


def test_clockwise_degrees_become_ccw_radians_in_the_laser_frame():
    deg = np.array([0.0, 90.0, 180.0, 270.0, 359.0])
    normal = device_to_laser_angles(deg, upside_down=False)
    assert normal == pytest.approx([0.0, -math.pi / 2, math.pi, math.pi / 2, math.radians(1.0)])
    flipped = device_to_laser_angles(deg, upside_down=True)
    assert flipped == pytest.approx([0.0, math.pi / 2, math.pi, -math.pi / 2, -math.radians(1.0)])
    assert np.all(normal > -math.pi) and np.all(normal <= math.pi)


def test_revolutions_are_cut_at_the_boundaries_and_timed():
    asm = RevolutionAssembler(sample_period_s=1 / 2000)
    n = 200
    angles = np.tile(np.arange(n) * 1.8, 3)
    new = np.tile(np.arange(n) == 0, 3)
    m = Measures(angles, np.full(3 * n, 1000.0), np.ones(3 * n, bool), new)
    revs = []
    for j in range(0, 3 * n, 50):  # 50 samples per chunk, 25 ms apart
        revs += asm.push(m.part(j, j + 50), t=(j + 50) / 2000)
    assert len(revs) == 2  # the first turn is cut at both ends, the last is open
    for r in revs:
        assert len(r.measures) == n
        assert r.period_s == pytest.approx(0.1, rel=1e-6)
    assert revs[1].stamp - revs[0].stamp == pytest.approx(0.1)


def _lidar_section(repo_root):
    data = yaml.safe_load((repo_root / "config/robot.yaml").read_text())
    return data["drivers"]["lidar"]


def test_robot_yaml_lidar_section_validates(repo_root):
    sec = _lidar_section(repo_root)
    cfg = DriverConfig.for_family("lidar", sec, Context(repo_root / "config/robot.yaml"), "drivers.lidar")
    assert cfg.backend == "rplidar"
    assert isinstance(cfg.params, RPLidarBackend.Params)
    assert cfg.params.port == "/dev/rplidar" and cfg.params.baudrate == 115200  # named by config/udev


@pytest.mark.parametrize("key, value, needle", [
    ("scan_mode", "turbo", "drivers.lidar.scan_mode: expected one of standard, express"),
    ("motor_pwm", 2000, "drivers.lidar.motor_pwm: expected a whole number >= 0 and <= 1023"),
    ("range_max_m", 0.1, "drivers.lidar.range_max_m: expected a number > range_min_m"),
    ("prot", "/dev/x", "drivers.lidar.prot: expected a known key"),
])
def test_bad_lidar_config_is_one_line(repo_root, key, value, needle):
    sec = dict(_lidar_section(repo_root), **{key: value})
    with pytest.raises(ConfigError) as e:
        DriverConfig.for_family("lidar", sec, Context("robot.yaml"), "drivers.lidar")
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_missing_port_is_reported(repo_root):
    with pytest.raises(ConfigError, match="drivers.lidar.port: expected a value"):
        DriverConfig.for_family("lidar", {"backend": "rplidar"}, Context("robot.yaml"), "drivers.lidar")
