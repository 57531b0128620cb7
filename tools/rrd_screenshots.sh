#!/usr/bin/env bash
# Screenshots of a semseq Rerun recording in the real Rerun web viewer (headless Chromium).
#
#   tools/rrd_screenshots.sh FILE.rrd OUT_DIR [ACTION...]
#
# Needs: `rerun` from the PyPI package rerun-sdk==0.36.3, Debian's `chromium`, `node` and `npm`.
# playwright-core is installed into a cache directory ($SEMSEQ_VIEWER_CACHE, default
# ~/.cache/semseq-viewer), never into the repository. The recording is served on loopback only;
# the server started here is stopped on exit. ACTIONs are those of tools/rrd_screenshots.mjs; the
# default (below) shoots every tab of the semseq blueprint. Coordinates are for the 1600 x 1000
# viewport with the blueprint's collapsed side panels; override them with the variables below.
# Example: tools/rrd_screenshots.sh out/semseq.rrd /tmp/shots   (about 2 minutes)
set -euo pipefail
rrd=$(realpath "$1")
out=$(mkdir -p "$2" && realpath "$2")
shift 2
here=$(cd "$(dirname "$0")" && pwd)
cache=${SEMSEQ_VIEWER_CACHE:-$HOME/.cache/semseq-viewer}
web_port=${WEB_PORT:-9090}
grpc_port=${GRPC_PORT:-9877}
wait_s=${WAIT:-70}

if [ ! -d "$cache/node_modules/playwright-core" ]; then
  mkdir -p "$cache"
  (cd "$cache" && npm install --silent --no-audit --no-fund playwright-core >/dev/null)
fi
cp "$here/rrd_screenshots.mjs" "$cache/"

rerun --bind 127.0.0.1 --web-viewer --serve-web "$rrd" --web-viewer-port "$web_port" --port "$grpc_port" \
  --renderer webgl >"$out/rerun-server.log" 2>&1 &
launcher=$!
# The PyPI `rerun` is a launcher that starts the real server as a child: stop that one too (found
# by the port it listens on), and only those two processes.
server=
stop() {
  [ -n "$server" ] && kill "$server" 2>/dev/null || true
  kill "$launcher" 2>/dev/null || true
}
trap stop EXIT
for _ in $(seq 1 60); do
  server=$(ss -ltnpH "sport = :$grpc_port" | grep -o 'pid=[0-9]*' | head -1 | cut -d= -f2 || true)
  if [ -n "$server" ] && (echo >/dev/tcp/127.0.0.1/"$web_port") 2>/dev/null; then break; fi
  sleep 1
done
[ -n "$server" ] || { echo "the Rerun server did not start (see $out/rerun-server.log)" >&2; exit 1; }

url="http://127.0.0.1:$web_port/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A$grpc_port%2Fproxy&renderer=webgl"
if [ $# -eq 0 ]; then
  # Every tab as a user sees it on opening (the time panel untouched: it plays the query
  # timeline), then the segments tab after switching the time panel to reference_frame.
  set -- "wait:$wait_s" shot:1-matches \
    click:${TAB_SEGMENTS:-265,40} wait:3 shot:2-segments \
    click:${TAB_EVAL:-360,40} wait:3 shot:3-evaluation \
    click:${TAB_SEGMENTS:-265,40} wait:2 click:${TIMELINE_MENU:-150,865} wait:2 \
    click:${TIMELINE_REFERENCE:-176,940} wait:4 shot:4-segments-reference_frame
fi
node "$cache/rrd_screenshots.mjs" "$url" "$out" "$@"
