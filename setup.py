"""Build of the optional C fast path of the plant model (sim_plant/_fastplant.c).

Everything else is in pyproject.toml. ``optional=True``: without a compiler the install goes on
and sim_plant.model uses its pure-Python code (``sim_plant.model.FAST_PATH`` is then False).
``-ffp-contract=off -fno-fast-math``: no FMA contraction and no reassociation, so that the C
code makes the same IEEE-754 operations as the Python code it transcribes (bit for bit).
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "sim_plant._fastplant",
            ["sim_plant/_fastplant.c"],
            optional=True,
            extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math"],
        )
    ]
)
