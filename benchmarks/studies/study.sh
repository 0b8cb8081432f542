#!/bin/sh
# Issue 11: the converged study (conf/profile/study.yaml), as DVC experiments in the workspace.
#   sh benchmarks/studies/study.sh [paper|reference|all] [dataset ...]     (default: all, every dataset)
# variant=paper trains the whole matrix (4 reconstruction + 2 super-resolution methods + BCI, 3 seeds);
# variant=reference (conf/variant/reference.yaml) the SIS family (sis, sis_local with the code's mixer,
# sis_wo_fusion) and BCI. Each variant then runs the report stage alone (--single-item), over the
# runs that exist, so one dataset per working stretch works: results/study/<variant>/.
# `dvc exp run` composes params.yaml and records dvc.lock for the study; the committed ones (quick
# profile) are restored at the end, so `make reproduce` stays as it was. Runs stay in DVC's cache
# (runs/study/, runs/reference/study/); their metrics and curves are copied to results/study/.
set -e
VARIANTS=${1:-all}
[ $# -gt 0 ] && shift
DATASETS=${*:-$(sh benchmarks/stages/python -c "import yaml; print(' '.join(yaml.safe_load(open('benchmarks/stages/matrix.yaml'))['matrix']['datasets']))")}
[ "$VARIANTS" = all ] && VARIANTS="paper reference"
DVC="sh benchmarks/stages/dvc"
for V in $VARIANTS; do
  case $V in
    paper) RECON="lsa_small feastnet tdeform sis"; SR="sis_local sis_wo_fusion bci" ;;
    reference) RECON="sis"; SR="sis_local sis_wo_fusion bci" ;;
    *) echo "study.sh: unknown variant '$V' (paper | reference | all)" >&2; exit 2 ;;
  esac
  TARGETS=""
  for D in $DATASETS; do
    for M in $RECON; do TARGETS="$TARGETS train_reconstruction@$D-$M"; done
    for M in $SR; do TARGETS="$TARGETS train_super_resolution@$D-$M"; done
    TARGETS="$TARGETS count_params@$D"
  done
  START=$(date +%s)
  echo "study.sh: variant=$V datasets=$DATASETS"
  $DVC exp run -S profile=study -S variant=$V $TARGETS
  $DVC exp run -S profile=study -S variant=$V --single-item report
  echo "study.sh: variant=$V done in $(( $(date +%s) - START )) s"
done
git checkout HEAD -- params.yaml dvc.lock   # HEAD: .dvc/config autostage stages them
