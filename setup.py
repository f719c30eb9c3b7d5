"""A build step, nothing else (the project is described in pyproject.toml): the wheel carries the
top-level config/ (robot configs, maps, scenarios, missions, the systemd unit, the udev rules) as
package data in robotnav/_bundled, where robotnav/core/resources.py finds it once installed. In a
checkout or an editable install, config/ is read where it is."""

import pathlib
import shutil

from setuptools import setup
from setuptools.command.build_py import build_py

CONFIG = pathlib.Path(__file__).resolve().parent / "config"
PATTERNS = ("*.yaml", "maps/*.yaml", "maps/*.pgm", "scenarios/*.yaml", "missions/*.yaml",
            "systemd/*.service", "udev/*.rules")


class BuildPyWithConfig(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return  # editable: robotnav reads config/ in the checkout
        dst = pathlib.Path(self.build_lib) / "robotnav" / "_bundled"
        for pattern in PATTERNS:
            for f in sorted(CONFIG.glob(pattern)):
                out = dst / f.relative_to(CONFIG)
                out.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(f, out)


setup(cmdclass={"build_py": BuildPyWithConfig})
