#!/bin/sh
# Instructions per cascade iteration of the growth bench's figures, by callgrind: each case runs
# 100 and 1100 iterations (APLOMB_IK_LOOP, no criterion); the difference over 1000 is the count
# of one iteration, free of loading and setup. Prints n, instructions, ratio to the OP3 and the
# log-log least-squares exponent. Needs valgrind; builds the bench in release first.
#   sh crates/ik/benches/callgrind.sh
set -eu
cd "$(dirname "$0")/../../.."
bin=$(cargo bench -p aplomb-ik --bench growth --no-run --message-format=json 2>/dev/null |
    sed -n 's/.*"executable":"\([^"]*growth[^"]*\)".*/\1/p' | tail -n 1)
[ -n "$bin" ] || { echo "growth bench executable not found" >&2; exit 1; }
out=$(mktemp -d)
for case in op3-20 human-42 figure-122; do
    for count in 100 1100; do
        APLOMB_IK_LOOP=$case:$count valgrind --tool=callgrind --callgrind-out-file="$out/$case-$count" "$bin" \
            >/dev/null 2>"$out/$case-$count.log" || { cat "$out/$case-$count.log" >&2; exit 1; }
        grep -q 'skipped' "$out/$case-$count.log" && { echo "$case skipped: ../shared not found"; continue 2; }
        sed -n 's/.*Collected : \([0-9]*\).*/\1/p' "$out/$case-$count.log" >"$out/$case-$count.ir"
    done
    n=$(echo "$case" | sed 's/.*-//')
    echo "$case $n $(cat "$out/$case-100.ir") $(cat "$out/$case-1100.ir")"
done | awk 'BEGIN { k = 0 }
    NF == 4 { name[k] = $1; n[k] = $2; ir[k] = ($4 - $3) / 1000; if ($1 == "op3-20") base = ir[k]; k++ }
    NF != 4 { print }
    END {
        printf "%-12s %5s %14s %8s\n", "figure", "n", "instr/iter", "x op3"
        for (i = 0; i < k; i++) {
            printf "%-12s %5d %14.0f %8s\n", name[i], n[i], ir[i], base ? sprintf("%.2f", ir[i] / base) : "-"
            x = log(n[i]); y = log(ir[i]); sx += x; sy += y; sxx += x * x; sxy += x * y
        }
        if (k >= 2) printf "fitted exponent (log-log least squares): instr ~ n^%.2f\n", (k * sxy - sx * sy) / (k * sxx - sx * sx)
    }'
rm -rf "$out"
