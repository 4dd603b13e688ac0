#!/usr/bin/env bash
# One dependency set of CI: a fresh virtual environment .ci-venv/NAME, an install and the test suite.
#   .ci/suite.sh NAME               the README's test command (install, ruff, suite), exactly as README.md has it,
#                                   then a check that requirements/lock.txt pinned everything it installed
#   .ci/suite.sh NAME PIP_ARGS...   torch==2.13.0, then `pip install PIP_ARGS... -e ".[test,minari,ray]"`, then the suite;
#                                   torch==2.13.0 is passed again so that no upgrade can move it
# PYTEST_ARGS (environment, optional) narrows the suite, e.g. to some test files.
# SAME_AS (environment, optional) names an earlier set: when it passed with exactly the packages this install got
# (pip freeze, .ci-venv/NAME.freeze), its run stands for this one and the suite is not run twice (the newest
# releases are often the lock's).
# Appends "NAME|ok-or-FAILED|seconds|versions" to .ci-venv/results.txt; exits with the set's exit code.
set -uo pipefail
cd "$(dirname "$0")/.."
installed_versions() {
  python - <<'EOF'
from importlib.metadata import PackageNotFoundError, version


def get(name: str) -> str:
    try:
        return version(name)
    except PackageNotFoundError:
        return "missing"


print("  ".join(f"{n} {get(n)}" for n in ("rsl-rl-lib", "gymnasium", "mujoco", "tensordict", "torch")))
EOF
}
name=$1
shift
venv=.ci-venv/$name
echo
echo "==================== [$name] ${*:-README test command with requirements/lock.txt} ===================="
start=$SECONDS
rm -rf "$venv"
# A fresh environment sees neither what the machine's Python has installed nor the user's site-packages.
unset PYTHONPATH
"${PYTHON:-python3}" -m venv "$venv" || exit 1
# shellcheck disable=SC1091
source "$venv/bin/activate"
if [ "$#" -eq 0 ]; then
  # The first bash block under "## Tests" in README.md: CI runs what a reader would type.
  readme_command=$(awk '/^## Tests/ {t = 1} t && /^```/ {if (b) exit; b = 1; next} b' README.md)
  if [ -z "$readme_command" ]; then
    echo "README.md has no bash block under '## Tests': CI needs the test command there" >&2
    exit 1
  fi
  echo "+ $readme_command"
  bash -c "$readme_command"
  code=$?
  # Once the project is installed: a dependency missing from the lock would have come in unpinned.
  if pip show -q mopo-wm 2>/dev/null; then
    python .ci/lock_covers.py requirements/lock.txt || code=1
  fi
else
  # No ruff here: the lint ran in the README command, and a newer ruff's new rules are no dependency problem.
  if pip install -q torch==2.13.0 && pip install -q "$@" torch==2.13.0 -e ".[test,minari,ray]"; then
    if [ -n "${SAME_AS:-}" ] && grep -q "^$SAME_AS|ok|" .ci-venv/results.txt \
      && cmp -s ".ci-venv/$SAME_AS.freeze" <(pip freeze --exclude-editable); then
      echo "[$name] installed exactly the packages of the passed set $SAME_AS (pip freeze): its test run stands"
      code=0
    else
      python -m pytest -q ${PYTEST_ARGS:-}
      code=$?
    fi
  else
    code=1
  fi
fi
if [ "$code" -eq 5 ]; then
  echo "[$name] pytest collected no tests: that is a failure here" >&2
  code=1
fi
versions=$(installed_versions)
pip freeze --exclude-editable > ".ci-venv/$name.freeze"
deactivate
status=ok
[ "$code" -eq 0 ] || status=FAILED
seconds=$((SECONDS - start))
echo "[$name] $status in ${seconds}s with $versions"
echo "$name|$status|$seconds|$versions" >> .ci-venv/results.txt
exit "$code"
