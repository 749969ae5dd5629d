#!/usr/bin/env bash
# The system tools the test suite needs, found or installed (Debian packages), so that no test skips:
#   cc + make   the C99 reference rig side (rig/c) is built and run by tests/rig/test_c_rig.py
#   node + npm  the independent MCAP reader (@mcap/core, tests/js) that validates the store's files
#   chromium    the headless browser (driven by Playwright, never a downloaded one) that renders the
#               HTML report (tests/pipelines/stages/test_run.py) and runs the studio's browser tests
set -euo pipefail
cd "$(dirname "$0")/.."
missing=()
command -v cc >/dev/null 2>&1 || missing+=(gcc libc6-dev)
command -v make >/dev/null 2>&1 || missing+=(make)
command -v node >/dev/null 2>&1 || missing+=(nodejs)
command -v npm >/dev/null 2>&1 || missing+=(npm)
command -v chromium >/dev/null 2>&1 || missing+=(chromium)
if [ ${#missing[@]} -gt 0 ]; then
  echo "system-deps: installing ${missing[*]}" >&2
  if [ "$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >&2
fi
# the npm packages of the MCAP reader test (pinned by tests/js/package-lock.json)
npm ci --prefix tests/js --no-audit --no-fund --loglevel=error >&2
echo "system-deps: cc $(cc -dumpversion), make, node $(node --version), npm $(npm --version)," \
  "$(chromium --version 2>/dev/null || echo 'chromium ?')" >&2
