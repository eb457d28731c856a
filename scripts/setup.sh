#!/usr/bin/env bash
# Installs what a fresh Debian 12 machine lacks (Open MPI, parallel HDF5, libclang for rsmpi's
# bindgen), idempotently, and builds thermosph in release mode. Sourced by the other scripts.
set -euo pipefail
need=()
for pkg in openmpi-bin libopenmpi-dev libhdf5-openmpi-dev hdf5-tools libclang-dev pkg-config; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || need+=("$pkg")
done
if [ ${#need[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need[@]}"
fi
# The study and plot scripts read HDF5 and draw with the machine's Python (pip, user-wide).
python3 -c "import numpy, h5py, matplotlib" 2>/dev/null || python3 -m pip install --quiet numpy h5py matplotlib
# Quiet, fast shared-memory transport; root is allowed to launch (containers, CI).
export OMPI_MCA_btl=self,vader OMPI_MCA_pml=ob1 OMPI_MCA_btl_vader_single_copy_mechanism=none
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
cd "$(dirname "${BASH_SOURCE[0]}")/.."
cargo build --release --quiet
