"""Build of the optional C fast path of the plant model (sim_plant/_fastplant.c).

Everything else is in pyproject.toml. ``optional=True``: without a compiler the install goes on
and sim_plant.model uses its pure-Python code (``sim_plant.model.FAST_PATH`` is then False).
``-ffp-contract=off -fno-fast-math``: no FMA contraction and no reassociation, so that the C
code makes the same IEEE-754 operations as the Python code it transcribes (bit for bit).
"""

import hashlib
from pathlib import Path

from setuptools import Extension, setup

SOURCE = "sim_plant/_fastplant.c"
# The source's digest, compiled in: sim_plant.model does not use a build of another source (an
# editable install is not rebuilt when the .c file changes by itself; make's stamp watches
# pyproject.toml, this file and the .c, so `make test` / `make run` rebuild it).
DIGEST = hashlib.sha256((Path(__file__).parent / SOURCE).read_bytes()).hexdigest()

setup(
    ext_modules=[
        Extension(
            "sim_plant._fastplant",
            [SOURCE],
            define_macros=[("FASTPLANT_SOURCE_SHA256", f'"{DIGEST}"')],
            optional=True,
            extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math"],
        )
    ]
)
