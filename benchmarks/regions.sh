#!/usr/bin/env bash
# Regenerates results/regions/ (the CSVs, figures and summaries quoted in results/campaigns.md and
# docs/regions.md).  ~15-30 min on 2 cores.  Usage: bash benchmarks/regions.sh [OUT]
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
OUT=${1:-results/regions}
T=.venv/bin/thrust-nmpc
for s in y,vy x,y y,z; do
  $T campaign roa 1 --slice $s --grid 101x101 --out $OUT/nmpc-t/${s/,/-} --quiet
done
$T campaign rays 1 --directions 300 --ellipsoid-samples 500 --out $OUT/nmpc-t/rays --quiet
W="--half-width x=3 --half-width y=3 --half-width z=3 --half-width vx=3 --half-width vy=3 --half-width vz=3"
$T campaign roa 4 --slice y,vy --grid 41x41 $W --steps 100 --out $OUT/u_loc/y-vy --quiet
for N in 10 12; do
  $T campaign roa 3 --horizon $N --slice y,vy --grid 21x21 $W --steps 100 --out $OUT/u-nmpc-N$N/y-vy --quiet
done
$T campaign rays 3 --horizon 12 --directions 40 --r-max 4 --ray-tol 0.05 --steps 100 --out $OUT/u-nmpc-N12/rays --quiet
