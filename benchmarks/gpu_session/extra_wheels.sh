#!/usr/bin/env bash
# Install the wheels of one carried folder (e.g. .dx1) next to gpu-setup's .dsite.
set -euo pipefail
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target .dsite-extra "$1"/*.whl
grep -q dsite-extra .dsite/env.sh || echo "export PYTHONPATH=\"$PWD/.dsite-extra:\$PYTHONPATH\"" >> .dsite/env.sh
echo "extra wheels: $(ls "$1")"
