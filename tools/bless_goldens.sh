#!/usr/bin/env bash
# Bless new golden outputs, deliberately: rerun the golden fixture run (fixtures/golden/args),
# show what changed against the committed goldens with `semseq diff`, then replace
# fixtures/golden/*.semseq.mcap. Commit the result together with the change that caused it, and
# say in the commit message why the outputs changed.
#
#   tools/bless_goldens.sh          # show the diff, then bless
#   tools/bless_goldens.sh --check  # show the diff only; exit 1 if the goldens are out of date
set -euo pipefail
cd "$(dirname "$0")/.."
check=false
[[ "${1:-}" == "--check" ]] && check=true

cargo build --quiet ${SEMSEQ_CARGO_FLAGS:-}
bin=${CARGO_TARGET_DIR:-target}/debug/semseq
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
mapfile -t args < <(grep -v '^#' fixtures/golden/args | sed '/^$/d')
"$bin" "${args[@]}" --out "$work/out" >/dev/null

status=0
if [[ -f fixtures/golden/query.semseq.mcap ]]; then
  "$bin" diff fixtures/golden "$work/out" || status=$?
else
  echo "no goldens yet"
  status=1
fi
if $check; then
  exit "$status"
fi
if [[ $status -eq 0 ]] && cmp -s "$work/out/query.semseq.mcap" fixtures/golden/query.semseq.mcap \
  && cmp -s "$work/out/reference.semseq.mcap" fixtures/golden/reference.semseq.mcap; then
  echo "goldens are up to date (byte-identical); nothing to bless"
  exit 0
fi
cp "$work/out/query.semseq.mcap" "$work/out/reference.semseq.mcap" fixtures/golden/
echo "blessed: fixtures/golden/{query,reference}.semseq.mcap (review with git diff --stat, then commit)"
