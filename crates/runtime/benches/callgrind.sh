#!/bin/sh
# Instructions of one Controller::tick of the tick bench, by callgrind: the bench runs its
# warm-up and then 100 and 1100 ticks (APLOMB_TICK_LOOP, no criterion) with collection on
# inside Controller::tick only; the difference over 1000 ticks is the count of one tick, free
# of the warm-up and the simulated robot. Prints the figure and the functions that take the
# most instructions in the longer run. Needs valgrind; builds the bench in release first.
#   sh crates/runtime/benches/callgrind.sh [BENCH_BINARY]
set -eu
cd "$(dirname "$0")/../../.."
bin=${1:-}
if [ -z "$bin" ]; then
    bin=$(cargo bench -p aplomb-runtime --bench tick --no-run --message-format=json 2>/dev/null |
        sed -n 's/.*"executable":"\([^"]*tick[^"]*\)".*/\1/p' | tail -n 1)
fi
[ -n "$bin" ] || { echo "tick bench executable not found" >&2; exit 1; }
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
for count in 100 1100; do
    APLOMB_TICK_LOOP=$count valgrind --tool=callgrind --toggle-collect='*Controller::tick*' \
        --callgrind-out-file="$out/$count" "$bin" >"$out/$count.json" 2>"$out/$count.log" ||
        { cat "$out/$count.log" >&2; exit 1; }
    sed -n 's/.*Collected : \([0-9]*\).*/\1/p' "$out/$count.log" >"$out/$count.ir"
done
short=$(cat "$out/100.ir")
long=$(cat "$out/1100.ir")
echo "bench: $bin"
echo "ticks: $(cat "$out/1100.json")"
awk -v a="$short" -v b="$long" 'BEGIN { printf "instructions per Controller::tick: %.0f\n", (b - a) / 1000 }'
# the 12 functions with the most instructions of their own (summed over their source files)
callgrind_annotate --inclusive=no --auto=no --threshold=100 "$out/1100" 2>/dev/null |
    sed -n '/file:function/,$p' | tail -n +3 | sed '/^ *$/q' |
    awk -v ticks=1100 '$1 ~ /^[0-9,]+$/ {
            n = $1; gsub(",", "", n); f = $0; sub(/^[^:]*:/, "", f); sub(/ \[[^]]*\]$/, "", f)
            ir[f] += n; total += n
        }
        END { for (f in ir) printf "%12.0f %5.1f %%  %s\n", ir[f] / ticks, 100 * ir[f] / total, f }' |
    sort -rn | head -n 12 | sed '1i\  per tick   share  function (instructions of its own, averaged over all 1100 ticks incl. warm-up)'
