"""The ``mpu9250`` backend against the fake SMBus."""

from __future__ import annotations

import errno
import logging
import math
import threading
import time

import numpy as np
import pytest
import yaml

from drivers.base import DriverDeps
from drivers.imu import registers as R
from drivers.imu.fake_smbus import ConstantMotion, FakeMpu9250
from drivers.imu.mpu9250 import Mpu9250
from robotnav.cli import main
from robotnav.config import DriverConfig
from robotnav.core.clock import MonotonicClock, SimClock
from robotnav.core.configschema import Context
from robotnav.core.errors import ConfigError, DeviceError

G = R.GRAVITY_MPS2
FIELD = (22e-6, -5e-6, -41e-6)
DT = 0.01


def make(bus=None, clock=None, **kw):
    clock = clock or SimClock()
    bus = bus or FakeMpu9250(ConstantMotion(mag=FIELD), clock=clock)
    params = Mpu9250.Params(**{"reset_wait_s": 0.0, **kw})
    return Mpu9250(params, DriverDeps(clock, smbus=bus, threaded=False)), bus, clock


def collect(imu, clock, n):
    out = []
    for _ in range(n):
        clock.advance(DT)
        out += imu.read_samples()
    return out


def test_samples_at_rest_in_si_units():
    imu, bus, clock = make()
    with imu:
        assert imu.chip == "MPU9250" and imu.has_magnetometer
        assert "AK8963" in imu.identity().model
        got = collect(imu, clock, 20)
    assert len(got) == 20
    stamps = np.array([s.stamp for s in got])
    assert np.allclose(np.diff(stamps), DT)
    for s in got:
        assert s.accel == pytest.approx([0, 0, G], abs=2e-3)
        assert s.gyro == pytest.approx([0, 0, 0], abs=1e-9)
    mags = np.array([s.mag for s in got if s.mag is not None])
    assert len(mags) >= 15  # 100 Hz magnetometer, 100 Hz sampling: nearly every sample has one
    assert np.allclose(mags, FIELD, atol=0.3e-6)  # 0.15 µT steps, ASA-adjusted
    assert imu.temperature_c == pytest.approx(25.0, abs=0.01)
    assert imu.health().ok


def test_setup_writes_the_configured_scales_and_rate():
    imu, bus, clock = make(rate_hz=200, accel_range_g=8, gyro_range_dps=1000, dlpf_hz=92)
    with imu:
        assert bus.mpu[R.SMPLRT_DIV] == 4 and imu.device_rate_hz == 200
        assert bus.mpu[R.ACCEL_CONFIG] == 2 << 3 and bus.mpu[R.GYRO_CONFIG] == 2 << 3
        assert bus.mpu[R.CONFIG] == 2
        assert not bus.asleep
        assert bus.mag_mode == R.AK_MODE_CONT_100HZ and bus.ak[R.AK_CNTL1] & R.AK_BIT_16
    assert bus.asleep  # powered down on close


@pytest.mark.parametrize("g, dps", [(2, 250), (16, 2000)])
def test_output_does_not_depend_on_full_scale(g, dps):
    motion = ConstantMotion(accel=(1.5, -0.5, G), gyro=(0.3, -0.2, 1.0))
    clock = SimClock()
    imu, _, _ = make(FakeMpu9250(motion, clock=clock), clock, accel_range_g=g, gyro_range_dps=dps)
    with imu:
        s = collect(imu, clock, 1)[0]
    res_a = G * g / 32768 * 1.01
    res_g = math.radians(dps) / 32768 * 1.01
    assert s.accel == pytest.approx([1.5, -0.5, G], abs=res_a)
    assert s.gyro == pytest.approx([0.3, -0.2, 1.0], abs=res_g)


def test_mount_rotation_turns_vectors_into_the_robot_frame():
    clock = SimClock()
    motion = ConstantMotion(accel=(1.0, 0.0, G), gyro=(0.5, 0.0, 0.0), mag=(20e-6, 0.0, 0.0))
    imu, _, _ = make(FakeMpu9250(motion, clock=clock), clock, mount_rpy_rad=(0.0, 0.0, math.pi / 2))
    with imu:
        s = [x for x in collect(imu, clock, 3) if x.mag is not None][0]
    # the chip's x points along the robot's y (yawed +90°)
    assert s.accel == pytest.approx([0.0, 1.0, G], abs=3e-3)
    assert s.gyro == pytest.approx([0.0, 0.5, 0.0], abs=1e-3)
    assert s.mag == pytest.approx([0.0, 20e-6, 0.0], abs=0.3e-6)


def test_calibration_file_is_applied(tmp_path):
    cal = tmp_path / "imu_cal.yaml"
    cal.write_text(yaml.safe_dump({
        "gyro_bias_radps": [0.01, -0.02, 0.03],
        "accel_offset_mps2": [0.1, 0.0, -0.2],
        "accel_scale": [1.0, 1.0, 0.5],
        "mag_hard_iron_T": [2e-6, 0.0, 0.0],
        "mag_soft_iron": [[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
    }))
    clock = SimClock()
    motion = ConstantMotion(accel=(0.1, 0.0, G), gyro=(0.01, -0.02, 0.03), mag=(12e-6, 0.0, -40e-6))
    imu, _, _ = make(FakeMpu9250(motion, clock=clock), clock, calibration_file=str(cal))
    with imu:
        s = [x for x in collect(imu, clock, 3) if x.mag is not None][0]
    assert s.gyro == pytest.approx([0, 0, 0], abs=1e-3)
    assert s.accel == pytest.approx([0.0, 0.0, (G + 0.2) * 0.5], abs=3e-3)
    assert s.mag == pytest.approx([20e-6, 0.0, -40e-6], abs=0.6e-6)


@pytest.mark.parametrize("content, needle", [
    ({"accel_scale": [1.0, 0.0, 1.0]}, "accel_scale[1]: expected a number > 0, got 0"),
    ({"mag_soft_iron": [[1, 0, 0], [0, 1, 0], [0, 0, 0]]}, "mag_soft_iron: expected an invertible 3x3 matrix"),
    ({"gyro_bias": [0, 0, 0]}, "gyro_bias: expected a known key"),
    ({"gyro_bias_radps": [0, 0]}, "gyro_bias_radps: expected a list of 3"),
])
def test_bad_calibration_file_is_one_line(tmp_path, content, needle):
    cal = tmp_path / "cal.yaml"
    cal.write_text(yaml.safe_dump(content))
    with pytest.raises(ConfigError) as e:
        make(calibration_file=str(cal))
    assert str(e.value).startswith(str(cal)) and needle in str(e.value) and "\n" not in str(e.value)


def test_mpu6500_is_detected_and_runs_without_magnetometer(caplog):
    clock = SimClock()
    bus = FakeMpu9250(who_am_i=0x70, clock=clock)
    imu, _, _ = make(bus, clock)
    with caplog.at_level(logging.INFO, logger="drivers.imu.mpu9250"), imu:
        assert imu.chip == "MPU6500" and not imu.has_magnetometer
        got = collect(imu, clock, 5)
    assert len(got) == 5 and all(s.mag is None for s in got)
    assert "no magnetometer" in imu.identity().model
    assert "MPU6500" in caplog.text and "has no magnetometer" in caplog.text
    assert bus.transfers["ak_read"] == 0 and bus.transfers["nack"] == 0  # it never even tried


def test_mpu9255_has_a_magnetometer():
    clock = SimClock()
    imu, _, _ = make(FakeMpu9250(who_am_i=0x73, clock=clock), clock)
    with imu:
        assert imu.chip == "MPU9255" and imu.has_magnetometer


def test_unknown_chip_is_a_clear_error():
    clock = SimClock()
    imu, bus, _ = make(FakeMpu9250(who_am_i=0x68, clock=clock), clock)
    with pytest.raises(DeviceError) as e:
        imu.open()
    msg = str(e.value)
    assert "WHO_AM_I reads 0x68" in msg and "0x71 (MPU9250)" in msg and "0x70 (MPU6500)" in msg


def test_silent_chip_is_a_clear_error():
    clock = SimClock()
    bus = FakeMpu9250(clock=clock)
    bus.unplug()
    imu, _, _ = make(bus, clock)
    with pytest.raises(DeviceError, match=r"address 0x68: no answer \(errno 121"):
        imu.open()


def test_magnetometer_missing_runs_without_it(caplog):
    clock = SimClock()
    bus = FakeMpu9250(magnetometer=False, clock=clock)  # an MPU9250 whose AK8963 is dead
    imu, _, _ = make(bus, clock)
    with caplog.at_level(logging.WARNING, logger="drivers.imu.mpu9250"), imu:
        assert imu.chip == "MPU9250" and not imu.has_magnetometer
        got = collect(imu, clock, 3)
    assert got and all(s.mag is None for s in got)
    assert "does not answer at 0x0C" in caplog.text


def test_magnetometer_comes_back_after_the_mpu_loses_bypass():
    imu, bus, clock = make(accel_range_g=8, max_consecutive_errors=3)
    with imu:
        collect(imu, clock, 3)
        # something resets the MPU (a brown-out): bypass off, full scales back to ±2 g
        bus.write_byte_data(0x68, R.PWR_MGMT_1, R.PWR_H_RESET)
        assert not bus.bypass_enabled
        got = collect(imu, clock, 10)
        assert bus.bypass_enabled and imu.has_magnetometer
        assert imu.counters()["mag_errors"] == 1 and imu.counters()["reinits"] == 1
        late = got[-4:]
        assert any(s.mag is not None for s in late)
        for s in late:  # and the accelerometer is right again, not off by the lost full scale
            assert s.accel == pytest.approx([0, 0, G], abs=5e-3)
        assert all(abs(s.accel[2] - G) < 5e-3 for s in got)  # no sample at the wrong scale was published


def test_a_reset_chip_without_magnetometer_is_found_and_set_up_again():
    clock = SimClock()
    bus = FakeMpu9250(who_am_i=0x70, clock=clock)
    imu, _, _ = make(bus, clock, accel_range_g=8)
    with imu:
        collect(imu, clock, 3)
        bus.write_byte_data(0x68, R.PWR_MGMT_1, R.PWR_H_RESET)  # now at ±2 g
        got = collect(imu, clock, 150)  # the configuration is checked about once a second
        assert imu.counters()["reinits"] == 1
        assert bus.mpu[R.ACCEL_CONFIG] == 2 << 3
    for s in got[-20:]:
        assert s.accel == pytest.approx([0, 0, G], abs=5e-3)


def test_magnetic_overflow_samples_are_dropped():
    imu, bus, clock = make()
    with imu:
        collect(imu, clock, 2)
        bus.overflow_mag(1)
        got = collect(imu, clock, 3)
    assert imu.counters()["mag_overflows"] == 1
    assert sum(s.mag is None for s in got) >= 1 and len(got) == 3


@pytest.mark.parametrize("err", [errno.EREMOTEIO, errno.EIO])
def test_isolated_i2c_errors_are_counted_not_fatal(err):
    imu, bus, clock = make(max_consecutive_errors=3)
    with imu:
        collect(imu, clock, 2)
        bus.fail_next(2, err)
        got = collect(imu, clock, 4)
        assert imu.counters()["i2c_errors"] == 2
        assert len(got) == 2 and imu.health().ok


def test_consecutive_i2c_errors_fail_the_imu_and_it_recovers(caplog):
    imu, bus, clock = make(max_consecutive_errors=4, retry_after_s=0.5)
    with imu:
        collect(imu, clock, 3)
        bus.unplug(errno.EIO)
        with caplog.at_level(logging.WARNING):
            collect(imu, clock, 6)
        h = imu.health()
        assert not h.ok and "odometry only" in h.status and "errno 5" in h.status
        assert "odometry only" in caplog.text
        assert imu.counters()["i2c_errors"] == 4  # then it stops hammering the bus
        collect(imu, clock, 60)  # retries every 0.5 s while unplugged
        attempts = imu.counters()["reinit_attempts"]
        assert attempts >= 1 and not imu.health().ok
        bus.plug()  # back, power-cycled: the driver must set it up again
        got = collect(imu, clock, 60)
        assert imu.counters()["recoveries"] == 1
        assert imu.health().ok and got
        assert got[-1].accel == pytest.approx([0, 0, G], abs=2e-3)
        assert bus.bypass_enabled and any(s.mag is not None for s in got[-5:])


def test_sleeping_chip_is_woken():
    clock = SimClock()
    bus = FakeMpu9250(clock=clock, asleep=True)
    imu, _, _ = make(bus, clock)
    with imu:
        s = collect(imu, clock, 1)[0]
    assert s.accel[2] == pytest.approx(G, abs=2e-3)


def test_sampling_thread_with_a_real_clock():
    clock = MonotonicClock()
    bus = FakeMpu9250(clock=clock)
    imu = Mpu9250(Mpu9250.Params(rate_hz=200, reset_wait_s=0.0), DriverDeps(clock, smbus=bus))
    got = []
    with imu:
        deadline = time.monotonic() + 5.0
        while len(got) < 30 and time.monotonic() < deadline:
            time.sleep(0.02)
            got += imu.read_samples()
    assert len(got) >= 30
    assert all(b.stamp > a.stamp for a, b in zip(got, got[1:], strict=False))
    assert not [t for t in threading.enumerate() if t.name == "mpu9250-sampler"]


def _imu_section(repo_root):
    return yaml.safe_load((repo_root / "config/robot.yaml").read_text())["drivers"]["imu"]


def test_robot_yaml_imu_section_validates(repo_root):
    cfg = DriverConfig.for_family("imu", _imu_section(repo_root), Context(repo_root / "config/robot.yaml"),
                                  "drivers.imu")
    assert cfg.backend == "mpu9250" and cfg.params.bus == 1 and cfg.params.address == 0x68


@pytest.mark.parametrize("key, value, needle", [
    ("address", 0x70, "drivers.imu.address: expected 0x68 or 0x69, got '0x70'"),
    ("dlpf_hz", 50, "drivers.imu.dlpf_hz: expected one of 5, 10, 20, 41, 92, 184"),
    ("rate_hz", 500, "drivers.imu.rate_hz: expected a number >= 1 and <= 200"),
    ("mount_rpy_rad", [0, 0], "drivers.imu.mount_rpy_rad: expected a list of 3"),
])
def test_bad_imu_config_is_one_line(repo_root, key, value, needle):
    sec = dict(_imu_section(repo_root), **{key: value})
    with pytest.raises(ConfigError) as e:
        DriverConfig.for_family("imu", sec, Context("robot.yaml"), "drivers.imu")
    assert needle in str(e.value)


def test_probe_imu_against_the_fake(capsys, tmp_path):
    out = tmp_path / "imu.json"
    assert main(["probe", "imu", "--fake", "mpu9250", "--seconds", "0.3", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "MPU9250 (WHO_AM_I 0x71)" in text and "AK8963 found" in text and "Hz achieved" in text
    rep = yaml.safe_load(out.read_text())
    assert rep["magnetometer"] and rep["rate_hz"] > 0 and rep["samples"] > 5
    assert rep["accel"]["z"]["mean"] == pytest.approx(G, abs=0.05) and rep["accel"]["z"]["std"] > 0


def test_probe_imu_mpu6500_and_missing_bus(capsys):
    assert main(["probe", "imu", "--fake", "mpu6500", "--seconds", "0.2"]) == 0
    assert "magnetometer: not found" in capsys.readouterr().out
    assert main(["probe", "imu", "--bus", "97", "--seconds", "0.2"]) == 1
    assert "robotnav: imu at I2C bus 97 address 0x68: cannot open /dev/i2c-97" in capsys.readouterr().err
