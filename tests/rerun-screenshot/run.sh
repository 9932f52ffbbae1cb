#!/usr/bin/env bash
# scripts/rerun-screenshot leaves nothing running: neither after a normal run nor when it is stopped
# (SIGTERM) while the browser waits for the viewer. Run by scripts/test; needs the Rerun CLI (the one
# scripts/test installs, or FACETWIN_RERUN_CLI) and Chromium, and says SKIPPED where one is missing.
# About 30 s.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cli="${FACETWIN_RERUN_CLI:-$root/.cache/rerun-sdk-0.36.3/bin/rerun}"
py="$(dirname "$cli")/python"
say() { echo "[rerun-screenshot test] $*"; }
if [ ! -x "$cli" ] || [ ! -x "$py" ]; then say "SKIPPED: no Rerun CLI (with its Python SDK) at $cli"; exit 0; fi
if ! command -v chromium >/dev/null && ! command -v chromium-browser >/dev/null; then
  say "SKIPPED: no chromium on PATH (apt-get install chromium)"; exit 0
fi
dir="$(mktemp -d "${TMPDIR:-/tmp}/facetwin-shot-test.XXXXXX")"
trap 'rm -rf "$dir"' EXIT
rrd="$dir/tiny.rrd"
RERUN_ANALYTICS=off "$py" - "$rrd" <<'PY'
import sys
import rerun as rr
rr.init("facetwin_screenshot_test")
rr.save(sys.argv[1])
for i in range(5):
    rr.set_time("sample", sequence=i)
    rr.log("x", rr.Scalars(float(i)))
PY

# What a run may leave: the server (its command line names our .rrd), Chromium (its DevTools port),
# anything listening on the three ports. Kills what it finds (our own leftovers) and says so.
left_over() {
  local pids found=0
  pids="$(pgrep -f -- "$rrd" || true; pgrep -f -- "--remote-debugging-port=9322" || true)"
  for p in $pids; do
    [ "$p" = "$$" ] && continue
    say "left running: $(ps -o pid=,args= -p "$p" | cut -c1-160)"
    kill -KILL "$p" 2>/dev/null || true
    found=1
  done
  for port in 9190 9976 9322; do
    if (exec 3<>"/dev/tcp/127.0.0.1/$port") 2>/dev/null; then say "port $port still listening"; found=1; fi
  done
  return "$found"
}
fail() { say "FAIL: $*"; exit 1; }

left_over || fail "something was running before the test started"
# 1. A normal run.
"$root/scripts/rerun-screenshot" "$rrd" "$dir/shot.png" 2 >"$dir/run1.log" 2>&1 \
  || { cat "$dir/run1.log"; fail "scripts/rerun-screenshot failed"; }
[ "$(head -c 4 "$dir/shot.png" | od -An -tx1 | tr -d ' ')" = 89504e47 ] || fail "no PNG written"
left_over || fail "processes left after a normal run"
# 2. Stopped while Chromium waits: once the DevTools port is up, SIGTERM to the script alone.
"$root/scripts/rerun-screenshot" "$rrd" "$dir/shot2.png" 120 >"$dir/run2.log" 2>&1 &
shot=$!
up=0
for _ in $(seq 1 120); do
  if (exec 3<>/dev/tcp/127.0.0.1/9322) 2>/dev/null; then up=1; break; fi
  sleep 0.5
done
[ "$up" = 1 ] || { kill -TERM "$shot"; wait "$shot" || true; cat "$dir/run2.log"; fail "Chromium did not come up"; }
sleep 2
kill -TERM "$shot"
rc=0; wait "$shot" || rc=$?
[ "$rc" = 143 ] || { cat "$dir/run2.log"; fail "stopped script exited $rc, not 143"; }
left_over || fail "processes left after SIGTERM"
say "PASS: nothing left running after a normal run and after SIGTERM"
