"""Print a pip constraints file pinning every direct dependency of rodopt (and of the extras named
on the command line) to the lowest version pyproject.toml allows: ``name>=X`` becomes ``name==X``
and ``name==X.Y.*`` becomes ``name==X.Y.0``.  CI installs the project with it to test the
oldest allowed versions, as a resolver's lowest-direct mode would."""
import re
import sys
import tomllib
from pathlib import Path

project = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())["project"]
specs = list(project["dependencies"])
for extra in sys.argv[1:]:
    specs += project["optional-dependencies"][extra]
for spec in specs:
    name = re.match(r"[A-Za-z0-9_.\-]+", spec).group(0)
    low = re.search(r">=\s*([0-9][^,;\s]*)", spec) or re.search(r"==\s*([0-9][^,;\s]*)", spec)
    if low is None:
        sys.exit(f"{spec!r} declares no lower bound: every dependency needs one")
    print(f"{name}=={low.group(1).replace('.*', '.0')}")
