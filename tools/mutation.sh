#!/usr/bin/env bash
# Mutation testing of controllers/ and plant/ with mutmut (docs/mutation.md). Not run in CI.
#
#   tools/mutation.sh              every mutant (about two minutes on 2 cores), then the score
#   tools/mutation.sh NAME ...     only these mutants (names as `mutmut results` prints them)
#   tools/mutation.sh --score      only the per-module score of the last run
#
# Configuration: [tool.mutmut] in pyproject.toml (the mutated folders and the fast unit tests
# that run against each mutant). Working copies go to mutants/ (git-ignored). One child
# process by default (the machine is shared); MUTMUT_CHILDREN=N to change it.
# Survivors named in the "Equivalent mutants" table of docs/mutation.md count as equivalent;
# the exit status is 1 if any other mutant survived.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}

if [ "${1:-}" != "--score" ]; then
    "$PY" -m mutmut run --max-children "${MUTMUT_CHILDREN:-1}" "$@"
fi

"$PY" -m mutmut results --all true | "$PY" -c '
import collections, pathlib, re, sys
doc = pathlib.Path("docs/mutation.md")
equivalent = set(re.findall(r"^\| `([^`]+)` \|", doc.read_text(), re.M)) if doc.exists() else set()
count = collections.defaultdict(collections.Counter)
left = []
for line in sys.stdin:
    name, _, status = line.strip().rpartition(": ")
    if not name:
        continue
    module = re.split(r"\.x[_\u01c1]", name, maxsplit=1)[0]
    if status == "survived" and name in equivalent:
        status = "equivalent"
    elif status == "survived":
        left.append(name)
    count[module][status] += 1
cols = ["killed", "survived", "equivalent", "no tests", "timeout"]
print("module".ljust(32) + "".join(f"{c:>11}" for c in cols) + "      other")
for module in sorted(count):
    c = count[module]
    other = sum(v for k, v in c.items() if k not in cols)
    print(f"{module:32}" + "".join(f"{c[k]:>11}" for k in cols) + f"{other:>11}")
print("survivors not listed as equivalent:", *left or ["none"], sep="\n  ")
sys.exit(1 if left else 0)
'
