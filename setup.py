"""Build the valve2d MuJoCo plugin (C) against the installed MuJoCo.

The plugin is an ordinary shared library (no Python C-API): valve2d loads it
with ctypes after MuJoCo's own library, and its constructor registers the
"valve2d.valve" plugin with MuJoCo. The same library exports the physics laws
that the Python side calls (valve2d.sim.laws).
"""
import os

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext


class BuildPlugin(build_ext):
    def build_extensions(self):
        import mujoco  # available: it is a build requirement

        root = os.path.dirname(mujoco.__file__)
        lib = [f for f in os.listdir(root) if f.startswith("libmujoco.so")]
        if not lib:
            raise RuntimeError(f"no libmujoco.so found in {root}")
        for ext in self.extensions:
            ext.include_dirs.append(os.path.join(root, "include"))
            ext.library_dirs.append(root)
            ext.extra_link_args.append(f"-l:{sorted(lib)[0]}")
        super().build_extensions()

    def get_export_symbols(self, ext):
        return []  # not a Python module: no PyInit_ symbol


setup(
    ext_modules=[
        Extension(
            "valve2d.sim._valve_native",
            sources=["sim/native/valve_laws.c", "sim/native/valve_step.c", "sim/native/valve_plugin.c",
                     "sim/native/valve_discrepancy.c"],
            include_dirs=["sim/native"],
            extra_compile_args=["-O2", "-std=c11", "-D_DEFAULT_SOURCE"],
        )
    ],
    cmdclass={"build_ext": BuildPlugin},
)
