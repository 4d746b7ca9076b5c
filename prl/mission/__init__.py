"""`prl up`: the distributed mission, supervised.

- `options`: what `prl up` was asked to run (typed); `plan`: which processes with which arguments (pure data, also
  `--dry-run`'s text); `folder`: the output folder, fresh or resumed; `supervisor`: readiness, the mission's
  messages, the recorder's drain, the outcome; `status`: the live table and the plain lines; `summary`:
  summary.json and the closing lines; `certs`: one machine's share of the secure profile's certificates;
  `deployment`: a mission across machines from one file (`--deploy FILE --machine NAME`); `dispatch`: every
  machine's part from one command, on Dask workers (`--deploy FILE --scheduler ADDRESS`).

It uses `prl.runtime` (processes, lifecycle) and `prl.recording` (recordings read, losses counted).
"""

PUBLIC = ("options", "plan", "folder", "supervisor", "certs", "deployment", "dispatch")
