"""The ``mastaim`` command line (SPEC §10): one module per verb group, each verb parses its options, makes
one call into :mod:`pipeline.app` (or the core) and renders the result (:mod:`pipeline.app.render`).

    aim.py     aim, error-map                 aiming without a day
    day.py     run, terrain, status, handoff, replay, traverse,
               traverse-handoff
    pick.py    pick, serve                    on a workspace's terrain
    rover.py   rover, spice, import-labels,   configs, exports and real data
               cameras, import-pair
    check.py   simulate, calibrate            the plan against the world
    sample.py  sample, demo                   the embedded sample
    options.py the shared options (defined once); base.py the app, the error mapping, the parsers

The grammar every verb follows (``tests/test_cli_conventions.py`` checks each verb against it):

- **Exit codes**: 0 success; 2 bad input, one line on stderr naming the file, the field (or the option), the
  value and what was expected; 3 a target refused by a check (the sheet is still written); 1 a bug.
- **Coordinates and other several-value options** take their values space-separated, in the order their
  metavar names (``--target-site N E D``, ``pick --site N E``, ``--range-m MIN MAX``, ``--hpr HEADING PITCH
  ROLL``); the same values comma-separated (``--target-site 14,1,0.3``) are accepted too.  The help shows the
  metavar and both spellings.
- **``--json``**: every verb that prints a result takes ``--json`` and then prints one JSON document on
  stdout (with its ``schema`` id; a sheet, the replay rows, a calibration block and the kernel index are
  documents of their own), nothing else.  ``serve`` is the one verb without it: it prints no result, it
  serves until interrupted, and its results are its HTTP API's JSON (``/openapi.json``).
- **``--out``**: where a verb's product is files, ``--out`` names it and is required (``run``, ``terrain``,
  ``replay``, ``traverse``, ``simulate``, ``calibrate``, ``error-map``, ``spice``, ``import-labels``,
  ``import-pair``, ``demo``; ``handoff`` writes into ``--to``).  Only ``aim`` (whose sheet is printed) and ``rover`` (``--urdf``, ``--spice``: the
  exports) write files just when asked.  An output never lies inside an input archive.
- **Overwriting**: an existing output *file* is refused unless ``--overwrite`` (``aim --out``, ``rover
  --urdf/--spice``); ``calibrate`` never overwrites a config.  An output *folder* belongs to its verb: a
  workspace resumes by its keys (only what changed re-runs), the other verbs refresh their own files in it.
- **``--help`` lists the choices**: ``--rerun-from`` names the day's stages (from the day's wiring,
  :func:`pipeline.app.day.wired_stage_names`), ``--fit`` the survey groups; a rover is a name under
  ``configs/rovers/`` or a YAML path, and an unknown name lists the known configs.
- **Names**: one meaning per option name across verbs (``--rover``, ``--settings``, ``--targets``,
  ``--force``: accept thin DEM support, ``--id``, ``--block ROWSxCOLS``); workspaces are ``WS``.  The few
  that differ on purpose (``sample --force`` rebuilds the cache, ``--out`` is what each verb writes,
  ``import-pair --id`` names the station archive, ...)
  are listed with their reasons in the test.

:func:`main` (the console entry point) sets the process's allocator first (:func:`pipeline.run.memory.
keep_freed_memory`: glibc keeps freed large blocks for reuse); importing this package has no such effect.
"""

from pipeline.run.memory import keep_freed_memory

from .base import app

# isort: off
from . import aim, day, pick, check, rover, sample  # noqa: F401, E402  (each registers its verbs, in this order)
# isort: on

__all__ = ["app", "main"]


def main():  # pragma: no cover - console entry point
    keep_freed_memory()  # glibc keeps freed large blocks for reuse (pipeline/run/memory.py); before the first array
    app()
