"""Write constraints.txt: the installed versions of hyswarm's dependency closure.

Run in the environment whose test run you vouch for (``python .ci/freeze_constraints.py test
xarray > constraints.txt``; ``+NAME`` also pins NAME's closure).  The closure starts from pyproject.toml's dependencies and the extras named
on the command line (default: test and xarray), follows each installed distribution's
requirements (markers evaluated here, extras followed when requested), and pins what is
installed.  ``pip freeze`` would also pin whatever else happens to be in the environment.
"""

from __future__ import annotations

import sys
import tomllib
from importlib import metadata
from pathlib import Path

from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]


# build tooling, never pinned: pip's isolated builds take their own (pyproject's build-system)
_UNPINNED = {"pip", "setuptools", "wheel"}


def main(args: list[str]) -> int:
    extras = [a for a in args if not a.startswith("+")]
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    todo = [Requirement(r) for r in project["dependencies"]]
    todo += [Requirement(a[1:]) for a in args if a.startswith("+")]  # +NAME: pin NAME too
    for extra in extras:
        todo += [Requirement(r) for r in project.get("optional-dependencies", {}).get(extra, [])]
    pins: dict[str, str] = {}
    seen: set[tuple[str, frozenset[str]]] = set()
    missing: list[str] = []
    while todo:
        req = todo.pop()
        key = (canonicalize_name(req.name), frozenset(req.extras))
        if key in seen:
            continue
        seen.add(key)
        try:
            dist = metadata.distribution(req.name)
        except metadata.PackageNotFoundError:
            missing.append(req.name)
            continue
        if canonicalize_name(req.name) not in _UNPINNED:
            pins[canonicalize_name(dist.metadata["Name"])] = dist.version
        for text in dist.requires or []:
            sub = Requirement(text)
            envs = [{**default_environment(), "extra": e} for e in ("", *req.extras)]
            if sub.marker is None or any(sub.marker.evaluate(env) for env in envs):  # type: ignore[arg-type]
                todo.append(sub)
    if missing:
        print(f"not installed here: {', '.join(sorted(set(missing)))}", file=sys.stderr)
        return 1
    print("# Tested versions of hyswarm's dependency closure (pip install -c constraints.txt ...).")
    print(f"# Regenerate: python .ci/freeze_constraints.py {' '.join(args)} > constraints.txt")
    for name in sorted(pins):
        print(f"{name}=={pins[name]}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:] or ["test"]))
