#!/bin/sh
# Issue 9: SIS and SIS (local) on synth_body (quick profile) with the conformal sphere map (auto) and
# the area-balanced one (balanced), everything else equal. Data and runs go under runs/sphere_map/
# (ignored); each run's metrics.json is copied to results/runs/sphere_map/<map>/<task>/synth_body/<method>/,
# which the report reads for the "sphere-map comparison" rows of tables/per_part.*.
# Usage (repository root): sh benchmarks/studies/sphere_map.sh   (then `dvc repro -f -s report`: the report
# stage alone; without -s, -f reruns every stage upstream of it too)
set -e
PY=${PYTHON:-$(sh benchmarks/stages/python -c 'import sys; print(sys.executable)')}
D=runs/sphere_map/data
P=$D/prepared/synth_body-small
$PY -m data_pipelines.prepare dataset=synth_body profile=quick paths.data=$D
NAMES=$($PY -c "import json; print('[' + ','.join(json.load(open('$P/manifest.json'))['part_names']) + ']')")
for MAP in auto balanced; do
  $PY -m data_pipelines.parameterize mesh=$P/template.ply labels=$P/labels.npy "part_names=$NAMES" \
    out=$D/sphere/synth_body-small-$MAP map_method=$MAP
done
$PY -m data_pipelines.hierarchy mesh=$P/template.ply out=$D/hierarchy/synth_body-small
for MAP in auto balanced; do
  for MT in sis:reconstruction sis_local:super_resolution; do
    M=${MT%%:*}; T=${MT##*:}
    RUN=runs/sphere_map/$MAP/$T/synth_body/$M
    $PY -m benchmarks.train dataset=synth_body method=$M task=$T profile=quick paths.data=$D \
      paths.sphere=$D/sphere/synth_body-small-$MAP sphere_map=$MAP hydra.run.dir=$RUN
    mkdir -p results/runs/sphere_map/$MAP/$T/synth_body/$M
    cp $RUN/metrics.json results/runs/sphere_map/$MAP/$T/synth_body/$M/metrics.json.tmp
    mv results/runs/sphere_map/$MAP/$T/synth_body/$M/metrics.json.tmp results/runs/sphere_map/$MAP/$T/synth_body/$M/metrics.json
  done
done
