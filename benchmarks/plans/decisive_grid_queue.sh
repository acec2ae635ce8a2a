#!/usr/bin/env bash
# The decisive comparison's queue (issue 46; plan: benchmarks/plans/decisive_grid_plan.md), two slots of one run each
# (one torch thread each), resumable: every step skips what is finished and resumes what was interrupted.
#   bash benchmarks/plans/decisive_grid_queue.sh            # from the repository root; logs in benchmarks/runs/
# Needs the authors' checkout at $HPG_PATH (default /work/ref/hpg):
#   git clone https://github.com/sahandrez/homomorphic_policy_gradient /work/ref/hpg
# Slot A: the pilot (seeds 900-903; ablations choose the setting, our DHPG for item 0). Slot B: item 0, the authors'
# own agents on the same env and seeds, and ours with the replay keeping the unclipped action (their replay's).
# The grid's fresh seeds are added here only after the plan's "Settings chosen" section is committed.
set -u
cd "$(dirname "$0")/../.."
export MUJOCO_GL=egl OMP_NUM_THREADS=1
HPG_PATH=${HPG_PATH:-/work/ref/hpg}
mkdir -p benchmarks/runs
LC="python benchmarks/learning_curves.py --table authors --steps 20000 --eval-freq 2000 --eval-episodes 10 --workers 1"
slot_a() {  # the ablations first (they choose the settings), then our DHPG on the pilot seeds (item 0)
    $LC --env DMC-cartpole-swingup-v0 --algos hpg_td3_ablation hpg_sac_ablation --seeds 900 901 902 903 \
        --name pilot_cartpole_authors
    $LC --env MountainCar3D-v0 --algos hpg_td3_ablation hpg_sac_ablation --td3-noise ou:0.5 --sac-noise ou:0.5 \
        --seeds 900 901 902 903 --name pilot_mc3d_authors_ou05
    $LC --env DMC-cartpole-swingup-v0 --algos hpg_td3_ablation hpg_td3 hpg_sac_ablation --seeds 900 901 902 903 \
        --name pilot_cartpole_authors
}
slot_b() {
    python benchmarks/authors_runs.py --hpg-path "$HPG_PATH" --agent hpg --env DMC-cartpole-swingup-v0 \
        --seeds 900 901 902 903 --steps 20000 --name pilot_cartpole_authors
    $LC --env DMC-cartpole-swingup-v0 --algos hpg_td3_unclipped --seeds 900 901 902 903 \
        --name pilot_cartpole_authors_unclipped
    python benchmarks/authors_runs.py --hpg-path "$HPG_PATH" --agent stochastichpg --env DMC-cartpole-swingup-v0 \
        --seeds 900 901 902 903 --steps 20000 --name pilot_cartpole_authors
}
case "${1:-both}" in
    a) slot_a ;;
    b) slot_b ;;
    both) slot_a > benchmarks/runs/queue_slot_a.log 2>&1 & slot_b > benchmarks/runs/queue_slot_b.log 2>&1 & wait ;;
esac
