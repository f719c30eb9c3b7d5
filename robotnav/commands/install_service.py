"""``robotnav install-service [--prefix DIR] [--user NAME] [--dry-run]``: write the systemd unit and
the udev rules for this installation, and print the steps that are left.

The unit is ``config/systemd/robotnav.service`` with this installation's ``robotnav`` and the
service's user filled in; the robot's configuration goes to ``/etc/robotnav/robot.yaml`` (from the
bundled one, never overwriting an edited file). ``--prefix`` writes everything under another root
(packaging, tests). ``--dry-run`` prints what would be written.
"""

from __future__ import annotations

import pathlib
import re
import shlex
import sys

UNIT_PATH = "etc/systemd/system/robotnav.service"
RULES_PATH = "etc/udev/rules.d/99-robotnav.rules"
CONFIG_PATH = "etc/robotnav/robot.yaml"


def add_parser(sub):
    p = sub.add_parser("install-service", help="write the systemd unit and udev rules; print the steps left")
    p.add_argument("--prefix", default="/", metavar="DIR", help="root to write under (default: /)")
    p.add_argument("--user", default="robot", metavar="NAME", help="the service's system user (default: %(default)s)")
    p.add_argument("--config", metavar="FILE",
                   help="robot configuration the service uses (default: /etc/robotnav/robot.yaml, "
                        "copied from the bundled robot.yaml if absent)")
    p.add_argument("--dry-run", action="store_true", help="print what would be written, write nothing")
    return p


def _robotnav_command() -> str:
    exe = pathlib.Path(sys.executable).parent / "robotnav"
    if exe.is_file():
        return shlex.quote(str(exe))
    return f"{shlex.quote(sys.executable)} -m robotnav"


def render_unit(template: str, *, user: str, command: str, config: str) -> str:
    out = re.sub(r"(?m)^User=.*$", f"User={user}", template)
    out = re.sub(r"(?m)^Group=.*$", f"Group={user}", out)
    return re.sub(r"(?m)^ExecStart=.*$", f"ExecStart={command} serve --config {shlex.quote(config)}", out)


def run(args) -> int:
    from robotnav.core import resources
    from robotnav.core.errors import UsageError

    if not re.fullmatch(r"[a-z_][a-z0-9_-]{0,31}", args.user):
        raise UsageError(f"--user: expected a system user name (lower case, digits, _ -), got {args.user!r}")
    data = resources.data_dir()
    root = pathlib.Path(args.prefix)
    config = args.config or "/" + CONFIG_PATH
    unit = render_unit((data / "systemd" / "robotnav.service").read_text(), user=args.user,
                       command=_robotnav_command(), config=config)
    files = [(root / UNIT_PATH, unit, True), (root / RULES_PATH, (data / "udev" / "99-robotnav.rules").read_text(), True)]
    if args.config is None:
        files.append((root / CONFIG_PATH, (data / "robot.yaml").read_text(), False))
    for path, text, overwrite in files:
        if not overwrite and path.exists():
            print(f"kept {path} (already there)")
            continue
        if args.dry_run:
            print(f"--- would write {path} ---\n{text.rstrip()}\n")
            continue
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
        except OSError as e:
            raise UsageError(f"cannot write {path}: {e.strerror} (run as root, or try --dry-run)") from None
        print(f"wrote {path}")
    print(NEXT_STEPS.format(user=args.user, config=config))
    return 0


NEXT_STEPS = """
Next steps (as root, on the Raspberry Pi):
  1. the service's user, in the serial and I2C groups:
       useradd --system --user-group --no-create-home --shell /usr/sbin/nologin --groups dialout,i2c {user}
     and yourself in its group, to use robotnav goto/status/...:  usermod -aG {user} $SUDO_USER
  2. I2C and the UART: raspi-config nonint do_i2c 0; raspi-config nonint do_serial_hw 0 (or
     dtparam=i2c_arm=on and enable_uart=1 in /boot/firmware/config.txt), then reboot
  3. the device names: udevadm control --reload && udevadm trigger; ls -l /dev/rplidar /dev/robotnav-mcu
  4. edit {config} (geometry, limits, map.file), check it: robotnav check-config {config}
  5. systemctl daemon-reload && systemctl enable --now robotnav; journalctl -u robotnav -f
  6. robotnav status   (it finds /run/robotnav/robotnav.sock), robotnav pose X Y YAW, robotnav goto X Y"""
