"""Build hook: compile flexctl's numba kernels into the package while it is built.

Everything else about the package is in ``pyproject.toml``. ``build_py`` copies the
sources as usual, then :func:`flexctl.kernels_build.build` compiles the kernels of the common
runs into ``flexctl/_kernels`` of the build, so the first run after ``pip install .``
compiles nothing (see :mod:`flexctl.kernels`). The kernels are an optimisation: if they
cannot be built, the package is built without them and says so, and runs compile on
first use as before. ``FLEXCTL_BUILD_KERNELS=0`` skips them; editable installs skip them.
A build is kept in ``~/.cache/flexctl/kernels`` (``FLEXCTL_KERNEL_CACHE``; empty: no cache)
and copied by the next install of the same sources on the same Python, numba and CPU
(:func:`flexctl.kernels_build.build_cached`).
"""

import os
import subprocess
import sys

from setuptools import setup
from setuptools.command.build_py import build_py


class build_py_with_kernels(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False) or os.environ.get(
                "FLEXCTL_BUILD_KERNELS", "1") == "0":
            return
        target = os.path.join(self.build_lib, "flexctl", "_kernels")
        code = ("import sys; sys.path.insert(0, sys.argv[1]); import flexctl.kernels_build as k; "
                "names, how = k.build_cached(sys.argv[2], quiet=True); "
                "print(f'flexctl: {len(names)} kernels {how} into the package' + "
                "(f' (from {k.cache_directory()})' if how == 'cached' else ''))")
        run = subprocess.run([sys.executable, "-c", code, self.build_lib, target],
                             capture_output=True, text=True)
        if run.returncode == 0:
            print(run.stdout.strip())
        else:
            why = (run.stderr.strip().splitlines() or ["no message"])[-1]
            print(f"flexctl: warning: kernels not compiled into the package ({why}); "
                  "the first run of each kind will compile them", file=sys.stderr)


setup(cmdclass={"build_py": build_py_with_kernels})
