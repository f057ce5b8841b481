#!/usr/bin/env bash
# mypy cannot follow setuptools' package-dir mapping (schemas/ -> dqpid.schemas,
# services/ -> dqpid.services), so lint checks a tree of symlinks laid out as installed.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
tree="$root/build/typecheck"
rm -rf "$tree" && mkdir -p "$tree/dqpid"
for entry in "$root"/dqpid/*; do ln -s "$entry" "$tree/dqpid/$(basename "$entry")"; done
ln -s "$root/schemas" "$tree/dqpid/schemas"
ln -s "$root/services" "$tree/dqpid/services"
echo "$tree"
