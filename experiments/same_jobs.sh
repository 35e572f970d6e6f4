#!/usr/bin/env bash
# Check that the Makefile and the Snakefile run the same jobs: the `aha` commands of `make -n` and of `snakemake -n
# -p`, whitespace-normalised and sorted, must be the same list. Arguments after the first go to both as settings,
# e.g. `experiments/same_jobs.sh snakemake LAYOUTS="3100 3105"` (make's spelling; the Snakefile's config keys are
# the same names in lower case).
#
#   experiments/same_jobs.sh [SNAKEMAKE] [NAME=VALUE ...]
set -euo pipefail
cd "$(dirname "$0")"
snakemake=${1:-snakemake}
shift || true
config=()
for kv in "$@"; do
    config+=("$(echo "${kv%%=*}" | tr '[:upper:]' '[:lower:]')=${kv#*=}")
done
norm() { sed 's/ > .*//; s/ && .*//; s/[[:space:]]\+/ /g; s/ *$//' | sort; }
mk=$(mktemp) sn=$(mktemp)
trap 'rm -f "$mk" "$sn"' EXIT
make -n "$@" | grep -E '^\S*aha ' | norm > "$mk"
"$snakemake" -s Snakefile -d . -n -p ${config:+--config "${config[@]}"} 2>/dev/null \
    | sed -n 's/^Shell command: //p' | grep -E '^\S*aha ' | norm > "$sn"
if ! diff -u "$mk" "$sn"; then
    echo "same_jobs: the Makefile and the Snakefile differ (- make, + snakemake)" >&2
    exit 1
fi
echo "same_jobs: make -n and snakemake -n list the same $(wc -l < "$mk") aha commands"
