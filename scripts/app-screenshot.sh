#!/usr/bin/env bash
# The docs' pictures of the terminal app (tmux at 120x36, rendered with colours by
# ../shared/tools/tui-screenshot.sh):
#   docs/figures/app.png       zara1's test split, window 1558 (pedestrian 90, the crowd
#                              around it), the ensemble at R = 5 %;
#   docs/figures/app-turn.png  the turn_left scenario's first window (as in
#                              docs/figures/recording-turn.png).
# Needs the data (scripts/fetch-data.sh) and tmux.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/pedcast-target}"
cargo build --release --locked --quiet
session="pedcast-shot-$$"
trap 'tmux kill-session -t "$session" 2>/dev/null || true' EXIT
wait_for() { # TEXT
  for _ in $(seq 300); do
    tmux capture-pane -p -t "$session" | grep -qF -- "$1" && return 0
    sleep 0.1
  done
  echo "app-screenshot: '$1' never appeared" >&2
  tmux capture-pane -p -t "$session" >&2
  exit 1
}
keys() { for k in "$@"; do tmux send-keys -t "$session" "$k"; done; }
tmux new-session -d -s "$session" -x 120 -y 36 "$CARGO_TARGET_DIR/release/pedcast --data-dir data"
wait_for "sources"
# zara1's test split is the fourth source; its window 1558 by the filter (#1558: an index).
keys Down Down Down Enter
wait_for "zara1 windows"
keys / "#" 1 5 5 8 Enter
wait_for "t (s)"
keys Tab
sleep 1
../shared/tools/tui-screenshot.sh "$session" docs/figures/app.png
# turn_left: the eighteenth source (Esc clears the filter first).
keys Escape Tab
for _ in $(seq 14); do keys Down; done
keys Enter
wait_for "turn_left windows"
keys Enter
wait_for "t (s)"
sleep 1
../shared/tools/tui-screenshot.sh "$session" docs/figures/app-turn.png
