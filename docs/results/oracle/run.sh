#!/usr/bin/env bash
# The oracle-backend benchmark of docs/results/oracle/report.md, in priority order: every
# command is resumable (finished episodes are skipped), so seeds 1-2 of the main run come last.
set -u
R=${1:-results/oracle-full}
J=${JOBS:-4}
B=".venv/bin/commcp bench run $R --jobs $J"
ALL=commcp,no-cp,com-control,no-answer-sharing,mmeuc,mmfbe
$B --methods $ALL --split test --robots 2 --seeds 1                       # 70 scenes x 6 methods, seed 0
for rate in 0.25 0.5 2 4; do                                             # message-rate sweep (rate 1: main run)
  $B --methods commcp,mmfbe --scenes 20 --seeds 1 --time.message_rate=$rate
done
$B --methods commcp,no-cp,mmeuc,mmfbe --scenes 20 --seeds 1 --robots 3   # 3 robots
$B --methods $ALL --split test --robots 2 --seeds 3                       # seeds 1 and 2
.venv/bin/commcp bench report $R
