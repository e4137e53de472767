#!/bin/bash
# A same-call before / after (issue 20.6) without a config switch for the old path: the
# project's code at REV exported into .baseline/ (s2e_jax, envs, experiments, assets; about
# 2.6 MB, ignored by git), carried beside the working tree, run by call_ab.sh.
#   bash experiments/device/make_baseline.sh 7b3363b     # then carry [".whlrl", ".baseline"]
set -euo pipefail
REV=${1:?usage: make_baseline.sh REV (the commit to time as the baseline)}
rm -rf .baseline && mkdir -p .baseline
git archive "$REV" s2e_jax envs experiments assets | tar -x -C .baseline
echo "$(git rev-parse --short "$REV") $(git log -1 --format=%s "$REV")" > .baseline/REV
echo "baseline: $(cat .baseline/REV) in .baseline/ ($(du -sh .baseline | cut -f1))"
