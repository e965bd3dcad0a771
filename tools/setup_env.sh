#!/usr/bin/env bash
# Idempotent set-up of everything thrust_nmpc needs on a fresh Debian machine:
#   1. the virtual environment .venv/ with the package (editable) and its test extras;
#   2. Debian's ASL (libamplsolver-dev) and cmake, when missing;
#   3. PyNumero's ASL interface library, built against Debian's ASL (the default
#      download of ASL needs the internet), so that SolverFactory('cyipopt') works.
# Each step says whether it ran or was already done.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
py=${PYTHON:-python3}
venv="$root/.venv"

if [ -x "$venv/bin/python" ]; then
  echo "[setup] .venv exists: skipped creating it"
else
  echo "[setup] creating .venv"
  "$py" -m venv "$venv"
fi

stamp="$venv/.thrust_nmpc-installed"
want=$(sha256sum pyproject.toml | cut -d' ' -f1)
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] && "$venv/bin/python" -c "import thrust_nmpc, pyomo, cyipopt, pytest, xdist, hypothesis" 2>/dev/null; then
  echo "[setup] Python dependencies installed: skipped pip"
else
  echo "[setup] installing thrust_nmpc and its dependencies into .venv"
  log="$venv/pip-install.log"
  { "$venv/bin/python" -m pip install -e ".[test]"; } > "$log" 2>&1 \
    || { tail -n 40 "$log" >&2; echo "[setup] pip install failed; full log: $log" >&2; exit 1; }
  echo "$want" > "$stamp"
fi

need_apt=()
dpkg -s libamplsolver-dev >/dev/null 2>&1 || need_apt+=(libamplsolver-dev)
command -v cmake >/dev/null 2>&1 || need_apt+=(cmake)
if [ ${#need_apt[@]} -eq 0 ]; then
  echo "[setup] libamplsolver-dev and cmake present: skipped apt-get"
else
  echo "[setup] installing ${need_apt[*]} with apt-get"
  sudo_=""; [ "$(id -u)" -eq 0 ] || sudo_="sudo"
  $sudo_ apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo_ apt-get install -y -qq "${need_apt[@]}" >/dev/null
fi

if "$venv/bin/python" -c "from pyomo.contrib.pynumero.asl import AmplInterface; import sys; sys.exit(0 if AmplInterface.available() else 1)" 2>/dev/null; then
  echo "[setup] PyNumero ASL library available: skipped build"
else
  header=$(dpkg -L libamplsolver-dev | grep '/asl_pfgh.h$' | head -n1)
  lib=$(dpkg -L libamplsolver-dev | grep '/libamplsolver\.so$' | head -n1)
  echo "[setup] building PyNumero ASL against $lib"
  "$venv/bin/python" -m pyomo.contrib.pynumero.build \
      -DASL_INCLUDE_DIR="$(dirname "$header")" -DASL_LIBRARY="$lib" \
      -DBUILD_AMPLASL_IF_NEEDED=OFF > "$venv/pynumero-build.log" 2>&1 \
    || { echo "[setup] PyNumero build failed; see $venv/pynumero-build.log" >&2; exit 1; }
fi
"$venv/bin/python" -c "import pyomo.environ as pe, sys; ok = pe.SolverFactory('cyipopt').available(); print('[setup] SolverFactory(\"cyipopt\").available() =', ok); sys.exit(0 if ok else 1)"
