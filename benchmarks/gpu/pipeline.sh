#!/bin/sh
# Step 4 of benchmarks/gpu/check.sh: a profile=test DVC pipeline on the device.
#   sh benchmarks/gpu/pipeline.sh DEVICE RUNS_JSON        (DEVICE: cuda | cpu)
# `dvc exp run -S profile=test -S train.device=DEVICE` for synth_face SIS (reconstruction) and SIS local
# (super-resolution), data stages included; then every run of the test profile → RUNS_JSON (scalar metrics,
# timing.json's inference block and precision), failing unless both runs are there. DVC's experiments
# need git: a copy of the project without .git (the device's) becomes a throwaway repository first;
# where git itself is missing, params.yaml is composed the same way and `dvc repro` runs without SCM.
set -eu
DEV=$1
RUNS_JSON=$2
PY=${PYTHON:-python3}
TARGETS="train_reconstruction@synth_face-sis train_super_resolution@synth_face-sis_local"
if [ -d .git ] || command -v git >/dev/null; then
  if [ ! -d .git ]; then
    git init -q && git add -A && git -c user.name=check -c user.email=check@localhost commit -qm "device copy"
  fi
  # shellcheck disable=SC2086
  "$PY" -m dvc exp run -S profile=test -S "train.device=$DEV" $TARGETS
else
  # no git on the machine: compose params.yaml as `exp run -S` would (DVC's own function), then repro
  echo "pipeline.sh: no git here: dvc repro with core.no_scm and params.yaml composed by dvc.utils.hydra"
  printf '[core]\n    no_scm = true\n' > .dvc/config.local
  "$PY" -c "import sys, os; from dvc.utils.hydra import compose_and_dump
compose_and_dump('params.yaml', os.path.abspath('conf'), None, 'config', '.', ['profile=test', 'train.device=' + sys.argv[1]])" "$DEV"
  # shellcheck disable=SC2086
  "$PY" -m dvc repro $TARGETS
fi
"$PY" - "$RUNS_JSON" <<'PYEOF'
import json, sys
from pathlib import Path

runs = {}
for m in sorted(Path("runs/test").rglob("metrics.json")):   # the profile's runs (runs/ is never carried)
    t = m.with_name("timing.json")          # a run folder (not its dvclive/ metrics)
    if ".inprogress" not in m.parts and t.is_file():
        timing = json.loads(t.read_text())
        met = json.loads(m.read_text())
        runs[str(m.parent)] = {"metrics": {k: v for k, v in met.items() if not isinstance(v, (list, dict))},
                               "inference": timing.get("inference", {}), "precision": timing.get("precision")}
Path(sys.argv[1]).write_text(json.dumps(runs, indent=1))
print(f"{len(runs)} run(s):", "; ".join(f"{k}: device {v['inference'].get('device')}, l2 {v['metrics'].get('l2_mm_mean')}"
                                         for k, v in runs.items()))
sys.exit(0 if len(runs) == 2 else 1)
PYEOF
