#!/usr/bin/env bash
# Set up the optional DOLFINx backend in ./.venv-dolfinx (Debian 12, run as root; idempotent).
#   bash scripts/setup_dolfinx.sh
# Installs Debian's DOLFINx 0.5.2 (python3-dolfinx-real, for /usr/bin/python3) and OpenBLAS
# (PETSc's direct solvers are ~8x slower with the reference BLAS), then a venv that sees the
# system packages, with netdsl and its test tools. numpy and scipy stay at the Debian versions
# (constraints file): Debian's DOLFINx, petsc4py and mpi4py are built against them. Never
# pip-install numpy, mpi4py or petsc4py into this venv.
set -euo pipefail
cd "$(dirname "$0")/.."

PY=/usr/bin/python3
VENV=.venv-dolfinx
PKGS="python3-dolfinx-real libopenblas0-pthread python3-venv openmpi-bin"

missing=""
for p in $PKGS; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
if [ -n "$missing" ]; then
  if [ "$(id -u)" != 0 ]; then
    echo "setup_dolfinx.sh: missing Debian packages:$missing (run as root)" >&2
    exit 1
  fi
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $missing >/dev/null
fi

[ -x "$VENV/bin/python" ] || "$PY" -m venv --system-site-packages "$VENV"

constraints=$(mktemp)
trap 'rm -f "$constraints"' EXIT
"$PY" -c 'import numpy, scipy; print(f"numpy=={numpy.__version__}\nscipy=={scipy.__version__}")' \
  > "$constraints"
"$VENV/bin/python" -m pip install -q --disable-pip-version-check -c "$constraints" -e ".[test]"

# h5py first: a registry h5py and Debian's DOLFINx link different HDF5 libraries.
"$VENV/bin/python" -c 'import h5py, dolfinx, dolfinx.fem.petsc, dolfinx.nls.petsc, netdsl
print("DOLFINx", dolfinx.__version__, "ready in .venv-dolfinx")'
