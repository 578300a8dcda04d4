#!/usr/bin/env bash
# Plant one hand-written mutant, run tests, put the file back: the content-matched
# replacements of issue 22's sweep (dropped clauses, swapped fields or arguments, off-by-one,
# unit or axis mix-ups), which cargo-mutants' operators do not generate.
#
#   tools/plant.sh FILE 'exact old text' 'new text' [cargo test args…]
#   tools/plant.sh crates/sim/src/cause.rs 'sightings.iter().any(|s| s.in_path_soon)' \
#       'sightings.iter().any(|s| s.in_path)' -p parallax-sim --lib
#
# Prints "caught: <failing tests>", "SURVIVED: …" or "unviable: <compile error>"; exit 0 when
# caught, 1 when it survived, 2 when the old text is not in the file exactly once, 3 when the
# mutant does not compile (say so; it is no catch). The file is restored from a copy taken
# before the change (uncommitted work in it is kept).
set -uo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 3 ] || { echo "usage: tools/plant.sh FILE OLD NEW [cargo test args…]" >&2; exit 2; }
file=$1 old=$2 new=$3
shift 3
backup=$(mktemp)
cp "$file" "$backup"
trap 'cp "$backup" "$file"; rm -f "$backup"' EXIT
python3 - "$file" "$old" "$new" <<'PY' || exit 2
import sys
path, old, new = sys.argv[1:4]
text = open(path).read()
if text.count(old) != 1:
    sys.exit(f"{path}: the old text occurs {text.count(old)} times, not once")
open(path, "w").write(text.replace(old, new))
PY
log=$(mktemp)
if cargo test --release "$@" >"$log" 2>&1; then
    echo "SURVIVED: $file: $old -> $new"
    rm -f "$log"
    exit 1
fi
if grep -q "could not compile" "$log"; then
    echo "unviable: $(grep -E '^error' "$log" | head -1)"
    rm -f "$log"
    exit 3
fi
echo "caught: $(grep -E '^test .* FAILED' "$log" | head -3 | tr '\n' ' ')"
rm -f "$log"
