#!/bin/sh
# The wheelhouse for a GPU machine that reaches no package index (issue 13; benchmarks/gpu/check.sh):
#   sh benchmarks/gpu/wheels.sh [DIR]          # default .whl/ (git-ignored), ~33 MB
# The GPU image brings Python 3.12, torch (CUDA build), numpy, scipy, pandas, matplotlib, h5py,
# torch_geometric, pytest and the other packages named in IMAGE_HAS below; this fetches every other
# package of requirements.lock, at the lock's exact version, as Python 3.12 x86-64 wheels (no
# dependencies resolved: the lock is the list). antlr4-python3-runtime 4.9.3 (omegaconf's parser)
# exists only as a source archive: it is pure Python, so a wheel is built from it here.
set -eu
repo=$(cd "$(dirname "$0")/../.." && pwd)
DIR=${1:-$repo/.whl}
PY=${PYTHON:-$repo/.venv/bin/python}
[ -x "$PY" ] || PY=python3
# packages of requirements.lock that the GPU image already holds (its package list, 2026-11-17)
IMAGE_HAS="aiohappyeyeballs aiohttp aiosignal attrs certifi charset-normalizer click cloudpickle colorama
contourpy cycler execnet filelock fonttools frozenlist fsspec h5py idna iniconfig jinja2 joblib kiwisolver
markdown-it-py markupsafe matplotlib mdurl mpmath multidict networkx numpy nvidia-ml-py packaging pandas
pathspec pillow pluggy propcache psutil pygments pyparsing pytest pytest-xdist python-dateutil pyyaml
requests rich scipy six sympy tabulate torch torch-geometric tqdm typing-extensions urllib3 xxhash yarl"
SOURCE_ONLY="antlr4-python3-runtime"
mkdir -p "$DIR"
pins=$("$PY" - "$repo/requirements.lock" "$IMAGE_HAS $SOURCE_ONLY" <<'PYEOF'
import re, sys
norm = lambda s: re.sub(r"[-_.]+", "-", s).lower()
skip = {norm(x) for x in sys.argv[2].split()}
for line in open(sys.argv[1]):
    line = line.split("#")[0].strip()
    if line and norm(line.split("==")[0]) not in skip:
        print(line)
PYEOF
)
src=$(grep -i "^antlr4-python3-runtime==" "$repo/requirements.lock")
echo "wheels.sh: $(echo "$pins" | wc -l) wheels + $src (built) → $DIR"
# shellcheck disable=SC2086
"$PY" -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_34_x86_64 --platform manylinux_2_31_x86_64 --platform manylinux_2_28_x86_64 \
  --platform manylinux_2_27_x86_64 --platform manylinux_2_26_x86_64 --platform manylinux_2_24_x86_64 \
  --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 --platform manylinux1_x86_64 \
  -d "$DIR" $pins
"$PY" -m pip wheel -q --no-deps --no-build-isolation -w "$DIR" "$src"
echo "wheels.sh: $(ls "$DIR"/*.whl | wc -l) wheels, $(du -sh "$DIR" | cut -f1)"
