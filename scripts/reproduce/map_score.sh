# Sourced by the mapping scripts of scripts/reproduce (after they set `bin`):
#   map_score WORLD SCAN CONFIG PRED SCORES [map options...]
# maps SCAN of WORLD with CONFIG into PRED (`wayfinder map`, its printout dropped) and scores it
# against the scan's ground truth into SCORES (`eval-map`: 30 random routes of seed 0, as JSON).
map_score() {
  local world=$1 scan=$2 config=$3 pred=$4 scores=$5
  shift 5
  "$bin" map --scans "$world" --scan "$scan" --config "$config" --out "$pred" "$@" >/dev/null
  "$bin" eval-map --pred "$pred" --truth "$world/connectivity/${scan}_connectivity.json" \
    --paths 30 --seed 0 --json > "$scores"
}
