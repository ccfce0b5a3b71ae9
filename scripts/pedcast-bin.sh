# Sourced by the scripts that run pedcast: sets `bin` to PEDCAST_BIN, or builds the
# release binary in the cargo target folder the test command uses
# (CARGO_TARGET_DIR, default ~/.cache/pedcast-target) and points at it.
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/pedcast-target}"
bin=${PEDCAST_BIN:-}
if [[ -z "$bin" ]]; then
  cargo build --release --locked >&2
  bin="$CARGO_TARGET_DIR/release/pedcast"
fi
