#!/usr/bin/env bash
# Regenerates results/regions/ (the CSVs, figures and summaries quoted in results/campaigns.md and
# docs/regions.md), then the comparison figures and the gap table (benchmarks/regions_report.py).
# Several hours on 2 cores (the closed loops that do not converge dominate).  Every campaign resumes
# where it stopped: re-run the script after an interruption.
#   bash benchmarks/regions.sh [OUT] [PART...]     PART: xn uloc certified unmpc flight paper153 report
#   WIDE_SLICES="y,vy" bash benchmarks/regions.sh ...   only these wide (closed-loop) slices of u-NMPC
#   and of the flight u-NMPC (default all three; results/campaigns.md says which were run)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
OUT=${1:-results/regions}
shift || true
PARTS=${*:-xn uloc certified unmpc flight paper153 report}
T=".venv/bin/thrust-nmpc campaign"
Q="--quiet --workers 2"
hw() { local a=$1 b=$2; echo "--half-width $a=$3 --half-width $b=$4"; }
has() { [[ " $PARTS " == *" $1 "* ]]; }
SLICES="y,vy x,y y,z"
WIDE_SLICES=${WIDE_SLICES:-$SLICES}
# the windows: X_N of the paper's NMPC-t and the certified sets (±0.6 m, ±1.5 m/s, the defaults);
# the closed-loop regions of the paper's controllers (±24 m, ±16 m/s) and of the flight u-NMPC (±8)
WIDE_P="--half-width x=24 --half-width y=24 --half-width z=24 --half-width vy=16"
WIDE_F="--half-width x=8 --half-width y=8 --half-width z=8 --half-width vy=8"

if has xn; then        # Scenario 1's NMPC-t: X_N (101 x 101), rays, inner ellipsoid
  for s in $SLICES; do $T roa 1 --slice $s --grid 101x101 --out $OUT/nmpc-t/${s/,/-} $Q; done
  $T rays 1 --directions 300 --ellipsoid-samples 500 --out $OUT/nmpc-t/rays $Q
fi
if has uloc; then      # Scenario 4: u_loc saturated onto U, closed loops of 30 s
  for s in $SLICES; do
    $T roa 4 --slice $s --grid 21x21 --steps 300 --out $OUT/u_loc/${s/,/-} $Q
    $T roa 4 --slice $s --grid 41x41 $WIDE_P --steps 300 --out $OUT/u_loc/${s/,/-}-wide $Q
  done
  $T rays 4 --directions 300 --r-max 40 --ray-tol 0.05 --steps 300 --out $OUT/u_loc/rays $Q
fi
if has certified; then # u-NMPC's certified sets {V_N <= c_l}: N = 10 (optimised growth bound), N = 12 (Table IV)
  for s in $SLICES; do
    $T roa 3 --horizon 10 --certificate optimized --only certified --slice $s --grid 81x81 --out $OUT/u-nmpc-N10/${s/,/-} $Q
    $T roa 3 --horizon 12 --certificate growth --only certified --slice $s --grid 81x81 --out $OUT/u-nmpc-N12/${s/,/-} $Q
  done
  $T rays 3 --horizon 10 --certificate optimized --only certified --directions 300 --r-max 4 --ray-tol 0.005 --out $OUT/u-nmpc-N10/rays-certified $Q
  $T rays 3 --horizon 12 --certificate growth --only certified --directions 300 --r-max 4 --ray-tol 0.005 --out $OUT/u-nmpc-N12/rays-certified $Q
fi
if has unmpc; then     # u-NMPC's empirical regions (closed loops of 20 s, casadi_sqp with IPOPT fallback)
  $T rays 3 --horizon 10 --only empirical --directions 40 --r-max 40 --ray-tol 0.5 --steps 200 --out $OUT/u-nmpc-N10/rays-empirical $Q
  $T rays 3 --horizon 12 --only empirical --directions 40 --r-max 40 --ray-tol 0.5 --steps 200 --out $OUT/u-nmpc-N12/rays-empirical $Q
  for s in $WIDE_SLICES; do
    $T roa 3 --horizon 10 --only empirical --slice $s --grid 17x17 $WIDE_P --steps 200 --out $OUT/u-nmpc-N10/${s/,/-}-wide $Q
  done
  $T roa 3 --horizon 12 --only empirical --slice y,vy --grid 17x17 $WIDE_P --steps 200 --out $OUT/u-nmpc-N12/y-vy-wide $Q
fi
if has flight; then    # the inner-loop-aware flight controllers on their augmented state (attitude at rest)
  for s in $SLICES; do $T roa experiment-nmpc-t --slice $s --grid 41x41 --out $OUT/flight-nmpc-t/${s/,/-} $Q; done
  $T rays experiment-nmpc-t --directions 60 --out $OUT/flight-nmpc-t/rays $Q
  $T rays experiment-u-nmpc --only certified --directions 30 --r-max 0.05 --ray-tol 0.0005 --out $OUT/flight-u-nmpc/rays-certified $Q
  $T rays experiment-u-nmpc --only empirical --directions 30 --r-max 16 --ray-tol 0.25 --steps 150 --out $OUT/flight-u-nmpc/rays-empirical $Q
  for s in $WIDE_SLICES; do
    $T roa experiment-u-nmpc --only empirical --slice $s --grid 13x13 $WIDE_F --steps 150 --out $OUT/flight-u-nmpc/${s/,/-}-wide $Q
  done
fi
if has paper153; then  # the paper's own certificate: N_U = 153, {V_N <= c} with c of (43)
  $T rays 3 --horizon 153 --certificate paper --only certified --directions 40 --r-max 2 --ray-tol 0.005 --out $OUT/u-nmpc-N153/rays-certified $Q
fi
if has report; then
  .venv/bin/python benchmarks/regions_report.py $OUT
fi
