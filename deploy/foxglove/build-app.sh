#!/usr/bin/env bash
# Build the Lichtblick web app (the open-source fork of Foxglove Studio) from its git repository with the
# npm registry only, into $DEST/lichtblick/web/.webpack, and copy it to $DEST/www (what screenshot.sh serves).
#
# Source: github.com/lichtblick-suite/lichtblick, tag v1.24.3 = commit 316dcfa7468a737b35b5f67da4ab7ff0f0ea397b,
# from a git directory of it (LICHTBLICK_GIT: a clone, bare or not; the default clones it from GitHub).
# Why v1.24.3 and not the newest (v1.28.1, 66adecb99): the newest needs @lichtblick/tsconfig 1.1.2,
# @lichtblick/eslint-plugin 2.0.7, @lichtblick/rosbag2 1.0.7, @lichtblick/rosbag2-web 1.0.5 and
# flatbuffers_reflection 1.3.0, none of which the npm registry serves (404); v1.24.3 is the newest release
# whose lockfile asks for only three things npm lacks, each replaced below. It has the "foxglove.sdk.v1"
# subprotocol (lichtblick #819, since v1.22.0), which `turret bridge --foxglove` requires.
#
# Three substitutions in package.json "resolutions" (yarn then re-resolves the lockfile):
#   @lichtblick/tsconfig 1.0.2 -> 1.0.0      (1.0.2 is not on npm; a base tsconfig.json)
#   @foxglove/schemas 1.9.0 / 1.10.2 -> 1.12.0 (neither is on npm; schema type definitions)
#   @electron/node-gyp git+https://github.com/electron/node-gyp#06b29aa -> npm:10.2.0-electron.1 (same
#       version; the git URL is unreachable; only the desktop/electron toolchain uses it)
# Toolchain: node v20.20.2 (Debian), yarn 3.6.3 (the repo's packageManager) from npm @yarnpkg/cli-dist,
# run through the repo's .yarn/yarn-wrapper.js with COREPACK_ROOT pointing at it (no corepack download).
#
# Measured here (2 shared cores, a Rust build running): yarn install 3m32s fetch (+1m34s link/build, the
# second attempt with the cache warm); `yarn web:build:prod` 4m11s wall.
# Not part of .ci/run (minutes of webpack and ~2 GB of node_modules); it made docs/figures/foxglove-live.png.
# usage: deploy/foxglove/build-app.sh [DEST]   (default target/foxglove)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
DEST=$(mkdir -p "${1:-$repo/target/foxglove}" && cd "${1:-$repo/target/foxglove}" && pwd)
TAG=v1.24.3
GITDIR=${LICHTBLICK_GIT:-$DEST/lichtblick.git}
if [ ! -d "$GITDIR" ]; then
  git clone --bare --filter=blob:none https://github.com/lichtblick-suite/lichtblick.git "$GITDIR"
fi
GITDIR=$(git -C "$GITDIR" rev-parse --absolute-git-dir)
mkdir -p "$DEST/tools" "$DEST/lichtblick"

# 1. the sources at the tag (three LFS-style binaries absent from the mirror are left out: test fixtures
#    and an icon source, none used by the web build)
git --git-dir="$GITDIR" archive "$TAG" -- . \
  ':!e2e/fixtures/assets/demo-shuffled.bag' \
  ':!packages/suite-base/src/test/fixtures/demo-shuffled.bag' \
  ':!packages/suite-desktop/resources/icon/BagIcon.afdesign' | tar -x -C "$DEST/lichtblick" || true
test -f "$DEST/lichtblick/web/webpack.config.ts"

# 2. yarn 3.6.3 from npm, behind the repo's wrapper
if [ ! -f "$DEST/tools/yarn3/package/bin/yarn.js" ]; then
  (cd "$DEST/tools" && npm pack @yarnpkg/cli-dist@3.6.3 && mkdir -p yarn3 && tar -xzf yarnpkg-cli-dist-3.6.3.tgz -C yarn3)
fi
mkdir -p "$DEST/tools/corepack-root3/dist"
echo "require(\"$DEST/tools/yarn3/package/bin/yarn.js\");" > "$DEST/tools/corepack-root3/dist/yarn.js"
export COREPACK_ROOT=$DEST/tools/corepack-root3
export YARN_NPM_REGISTRY_SERVER=https://registry.npmjs.org
export ELECTRON_SKIP_BINARY_DOWNLOAD=1 PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1 PUPPETEER_SKIP_DOWNLOAD=1 HUSKY=0

# 3. the substitutions
cd "$DEST/lichtblick"
python3 - <<'EOF'
import json, collections
p = "package.json"
d = json.load(open(p), object_pairs_hook=collections.OrderedDict)
d["resolutions"]["@lichtblick/tsconfig"] = "1.0.0"
d["resolutions"]["@foxglove/schemas"] = "1.12.0"
d["resolutions"]["@electron/node-gyp"] = "npm:10.2.0-electron.1"
open(p, "w").write(json.dumps(d, indent=2) + "\n")
EOF

# 4. install and build (niced: the machine is shared)
time nice -n 19 node .yarn/yarn-wrapper.js install
time nice -n 19 node .yarn/yarn-wrapper.js web:build:prod

# 5. what screenshot.sh serves
rm -rf "$DEST/www" && cp -r web/.webpack "$DEST/www"
echo "built: $DEST/www/index.html"

# the screenshot tool: playwright-core (drives /usr/bin/chromium: apt-get install chromium), pinned by
# deploy/foxglove/package-lock.json
npm ci --prefix "$here" --no-audit --no-fund --loglevel=error
