"""Build hook: ship the repository's ``configs/`` and ``campaigns/`` inside the wheel.

The TOML files stay where the README, the tests and the campaigns' relative paths
(``fdd = "../configs/fdd-paper.toml"``) expect them, at the top of the repository; building
the package copies both folders, unchanged, to ``clearance/data/configs`` and
``clearance/data/campaigns``, where :func:`clearance.config.shipped_dir` finds them in an
installed wheel.  Everything else is configured in ``pyproject.toml``.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
SHIPPED = ("configs", "campaigns")


class BuildPyWithShippedData(build_py):
    """``build_py`` that also copies the shipped configs and campaigns into the package."""

    def run(self) -> None:
        super().run()
        if self.editable_mode:  # an editable install reads the checkout's folders directly
            return
        for name in SHIPPED:
            dest = Path(self.build_lib) / "clearance" / "data" / name
            if dest.exists():
                shutil.rmtree(dest)
            shutil.copytree(ROOT / name, dest,
                            ignore=shutil.ignore_patterns("__pycache__", "*.pyc", ".*"))


setup(cmdclass={"build_py": BuildPyWithShippedData})
