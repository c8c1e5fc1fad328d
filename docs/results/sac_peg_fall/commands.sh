#!/usr/bin/env bash
# SAC peg insertion with joint PD: reached and lost (README.md).
#
#   RUN=/work/runs/sac_peg_fall/run/seed0 ARCHIVE=/work/runs/sac_peg_fall/archive/seed0 \
#       bash docs/results/sac_peg_fall/commands.sh measure
#   ROOT=/work/runs/sac_peg_fall bash docs/results/sac_peg_fall/commands.sh sac_peg_bootstrap
#   ROOT=/work/runs/sac_peg_fall bash docs/results/sac_peg_fall/commands.sh snapshot
#   bash docs/results/sac_peg_fall/commands.sh holds
#
# measure: one row per checkpoint of the single-seed rerun (seed 0, the cell's settings,
# every checkpoint kept in ARCHIVE by hard links, as the recipe keeps the last two),
# written to docs/results/sac_peg_fall/ (OUT: elsewhere; the row's seed 0:
#   RUN=/work/runs/sac_peg_fall/sac_peg_bootstrap/sac/peg_insertion/joint_pd/seed0 \
#   ARCHIVE=/work/runs/sac_peg_fall/archive_bootstrap/seed0 \
#   OUT=docs/results/sac_peg_fall/bootstrap_checkpoints \
#       bash docs/results/sac_peg_fall/commands.sh measure).
#
# sac_peg_bootstrap and its rule, written before it ran: the cell (SAC, peg insertion,
# joint PD, profile=reproduction, seeds 0-4 in one process, 2M steps each) with
# timeout_terminal=false: the value targets bootstrap through the 2 s time limit instead
# of taking it as terminal, so a state's target no longer depends on the step count the
# observation does not hold. Run to the budget (no stop at the criterion), so that what
# follows a crossing is seen. A seed holds when its rolling score over 100 episodes (the
# compact record's curve, every 10,000 steps) stays at or above 0.3 from its first
# crossing of 0.8 to 2M steps. Rule: the time-limit target is the cause of the falls if
# at least 4 of the 5 seeds reach the criterion and hold (the cell: 5 reach it, none
# holds, each falls to 0.01 or below); it is not if at most 1 seed holds; 2 or 3 leave
# it undecided on five seeds. Either way the row's steps to criterion over 100 and 500
# episodes go beside the cell's; a correction for the other SAC peg cells would be a
# row of its own.
#
# snapshot: the row's seeds as they stand (config and episodes, no summary) into the
# row's folder, while it runs; each seed's publish replaces its snapshot.
#
# holds: the rule applied to the committed records, the cell's and the row's, written to
# docs/results/sac_peg_fall/holds.md.
set -euo pipefail
ROOT=${ROOT:-runs/sac_peg_fall}
PUBLISH=${PUBLISH:-docs/results/sac_peg_fall}
PY=${PY:-python}
case "${1:-}" in
    measure)
        nice -n 10 "$PY" -m torchrl_actionspaces.tools.sac_checkpoints "$RUN" "$ARCHIVE" \
            --out "${OUT:-$PUBLISH}" ;;
    sac_peg_bootstrap)
        nice -n 5 "$PY" -m torchrl_actionspaces.study.sweep --root "$ROOT/sac_peg_bootstrap" \
            --publish "$PUBLISH/sac_peg_bootstrap" --compact --jobs 1 --seeds 0-4 \
            --algorithms sac --tasks peg_insertion --controllers joint_pd \
            --total-frames sac=2000000 profile=reproduction timeout_terminal=false \
            logger.backend=csv ;;
    snapshot)  # the row's seeds so far, while it runs (its publish replaces them)
        "$PY" -m torchrl_actionspaces.study.sweep --root "$ROOT/sac_peg_bootstrap" \
            --publish "$PUBLISH/sac_peg_bootstrap" --snapshot --seeds 0-4 \
            --algorithms sac --tasks peg_insertion --controllers joint_pd \
            --total-frames sac=2000000 profile=reproduction timeout_terminal=false ;;
    holds)
        "$PY" -m torchrl_actionspaces.analysis.holds \
            docs/results/reproduction/sac/peg_insertion/joint_pd \
            "$PUBLISH/sac_peg_bootstrap/sac/peg_insertion/joint_pd" \
            --floor 0.3 --out "$PUBLISH/holds.md" ;;
    *) echo "usage: $0 measure|sac_peg_bootstrap|snapshot|holds" >&2; exit 2 ;;
esac
