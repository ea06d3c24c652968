"""Everything is in pyproject.toml except one file: rewardlab-gymnasium.pth.

A ``.pth`` file has to sit at the top of site-packages, which no pyproject.toml table of
setuptools can place, so ``build_py`` copies it there; it makes ``gymnasium.make("rewardlab/...")``
work without importing anything first (Gymnasium 1.x has no plugin loader; see
``_rewardlab_gymnasium.py``).
"""

from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

PTH = "rewardlab-gymnasium.pth"


class BuildPyWithPth(build_py):
    def run(self) -> None:
        super().run()
        self.copy_file(PTH, str(Path(self.build_lib) / PTH), preserve_mode=False)

    def get_outputs(self, include_bytecode: bool = True) -> list[str]:
        return [*super().get_outputs(include_bytecode), str(Path(self.build_lib) / PTH)]


setup(cmdclass={"build_py": BuildPyWithPth})
