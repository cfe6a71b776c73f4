"""The run machinery: the keyed staged runner, code keys computed from the source, the workspace (staging,
atomic commits, manifests), the one-writer lock, fault injection, idle work, CPU, memory and BLAS-thread settings.

Workspaces, keys and stages (from the user guide)

A workspace (`--out WS`) holds `request.json` (the station, the effective
settings, rover, targets, previous workspace), `run_log.json` (per-stage
status and seconds of the last run), `sheet.json`/`sheet.txt`,
`catalogue.sqlite` and `stages/<name>/` with each stage's outputs and its
`manifest.json`. The day is wired in one place, `pipeline/app/day.py`: it
validates every input first (a run that exits 2 leaves the workspace
byte-identical), takes the workspace lock (`WS/.lock`, an `flock`: a second
writer exits 2 at once naming the holder's pid and start time; a lock left by
a killed process is taken over with a warning), picks the same- or
cross-station branch, and hands the stages to the runner
(`pipeline/run/runner.py`).

A stage's key is the hash of its parameters (its section of the settings),
its declared inputs (fine-grained: `stereo` reads only the navcam
calibration part of the rover config, `cloud` the mast chain to the navcams,
`aim` the chain to the MSCam, the body box and any calibration block), the
keys of the stages upstream, and its code: its own module and every project
module it imports, found transitively from the source (`pipeline/run/codehash.py`,
docstrings and comments excluded), never a hand-kept list. Each module's parse
is kept beside its bytecode (`__pycache__/NAME.<tag>.codekey.json`, under the
sha256 of its source and of `codehash.py`; not written with
`PYTHONDONTWRITEBYTECODE`), so a new process reads the keys instead of parsing
70 modules again. A stage is fresh
only when its recorded key equals the key computed now; `mastaim status`
says which input, parameter or module changed. A stage counts as done only
when its staging folder was renamed into place with the manifest inside: a
crash or kill mid-stage leaves nothing that counts. `MASTAIM_FAULT=STAGE:K`
kills the process at the stage's K-th progress report (`STAGE:commit` just
before the rename) for the crash tests. Settings are YAML mirroring
`pipeline/inputs/settings.py`, e.g.
`{terrain: {stereo: {downscale: 2}, grid: {cell_m: 0.05}}, displacement: {...}}`:
change `terrain.grid.cell_m` and only `dem` and what follows rerun; give a
new MSCam boresight in the rover config and only `aim`, `sheet` and `report` do.

`mastaim replay WS... --out DIR [--rover NEW]` copies each archived workspace
(hard links), recomputes the keys under the new config and reruns only the
stages whose key changed, then tables the change of every angle, window and
predicted pixel. Replaying A then B hands B over from the *replayed* A (its
`--previous` is remapped), so a calibration update flows through the chain.

May import: ``pipeline.errors``, ``pipeline.files``.
"""
