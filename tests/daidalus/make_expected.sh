#!/usr/bin/env bash
# Regenerate expected/: DaidalusAlerting, built from NASA DAIDALUS's public C++ source, over every scenario ×
# every configuration here, with and without hysteresis; and dta/'s DTA configurations over their scenarios.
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
# dta/: each configuration over the scenario its outputs are named for
for c in "$here"/dta/*.conf; do
  for s in $(ls "$here"/dta/expected | grep -- "__$(basename "$c" .conf)\(__nohys\)\?\.csv$" | sed 's/__.*//' | sort -u); do
    name="${s}__$(basename "$c" .conf)"
    "$build/DaidalusAlerting" --config "$c" --output "$here/dta/expected/$name.csv" "$here/scenarios/$s.daa" >/dev/null
    "$build/DaidalusAlerting" --nohystereis --config "$c" --output "$here/dta/expected/${name}__nohys.csv" \
      "$here/scenarios/$s.daa" >/dev/null
  done
done
rm -rf "$build"
