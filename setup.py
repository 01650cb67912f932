"""The one compiled module of formation-sil: the dense QP / MPC tick (controller/_dense_qp.c over
the plain-C core controller/dense_qp_core.c, which the exported controller FMU compiles too).

Everything else is declared in pyproject.toml.  The flags keep the arithmetic IEEE-exact and in
source order (no fused multiply-add, no fast-math), so a log verifies bit for bit across machines.
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "controller._dense_qp",
            sources=["controller/_dense_qp.c", "controller/dense_qp_core.c"],
            depends=["controller/dense_qp_core.h"],
            extra_compile_args=["-O2", "-std=c99", "-ffp-contract=off", "-fno-fast-math",
                                "-Wall", "-Wextra"],
        )
    ]
)
