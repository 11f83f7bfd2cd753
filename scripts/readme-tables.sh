#!/usr/bin/env bash
# Regenerates the comparison tables in docs/results.md (they lived in README.md before; the
# script keeps its name) from `asv sim --compare` on every shipped scenario, and the
# fair-baselines section from `asv tune --all`. Never edit the tables by hand; `cargo test`
# (tests/readme.rs) checks they match the code.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet --bin asv
asv=target/release/asv
scenarios="paper cybership2-plant mismatch-0.8 thrust-limits tight-limits disturbance-2x station-keeping law-switch waypoints-square vessel-example sensor-noise current-wind vectored-thrusters"
tables=$(mktemp)
for s in $scenarios; do
  if [ "$s" = paper ]; then
    "$asv" sim --compare >> "$tables"
  else
    { echo "<details><summary>$s</summary>"; echo; "$asv" sim --compare --config "configs/$s.toml"; echo; echo "</details>"; } >> "$tables"
  fi
  echo >> "$tables"
done
python3 - "$tables" <<'PY'
import sys, re
tables = open(sys.argv[1]).read().rstrip() + "\n"
doc = open("docs/results.md").read()
begin, end = "<!-- BEGIN comparison tables -->\n", "<!-- END comparison tables -->"
a, b = doc.index(begin) + len(begin), doc.index(end)
open("docs/results.md", "w").write(doc[:a] + tables + doc[b:])
PY
# The fair-baselines section: every law tuned on the paper scenario (deterministic: seed 1).
"$asv" tune --all --budget 60 --seed 1 > "$tables"
python3 - "$tables" <<'PY'
import sys
out = open(sys.argv[1]).read()
doc = open("docs/results.md").read()
begin, end = "<!-- BEGIN fair baselines -->\n", "<!-- END fair baselines -->"
a, b = doc.index(begin) + len(begin), doc.index(end)
open("docs/results.md", "w").write(doc[:a] + out + doc[b:])
PY
rm -f "$tables"
echo "docs/results.md tables regenerated"
