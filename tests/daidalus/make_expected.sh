#!/usr/bin/env bash
# Regenerate expected/: DaidalusAlerting, built from NASA DAIDALUS's public C++ source, over every scenario ×
# every configuration here, with and without hysteresis.
#   tests/daidalus/make_expected.sh /path/to/daidalus-checkout   (https://github.com/nasa/daidalus, v2.0.4)
# Needs g++ and make; not run by the test suite (the outputs it writes are the suite's goldens).
set -euo pipefail
src=$(cd "$1" && pwd)
here=$(cd "$(dirname "$0")" && pwd)
build=$(mktemp -d)
cp -r "$src/C++/." "$build/"
make -C "$build" -j2 lib examples >/dev/null
for s in "$here"/scenarios/*.daa; do
  for c in "$here"/configs/*.conf; do
    name="$(basename "$s" .daa)__$(basename "$c" .conf)"
    "$build/DaidalusAlerting" --config "$c" --output "$here/expected/$name.csv" "$s" >/dev/null
    "$build/DaidalusAlerting" --nohystereis --config "$c" --output "$here/expected/${name}__nohys.csv" "$s" >/dev/null
  done
done
rm -rf "$build"
