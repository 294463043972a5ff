"""Link torch, torchvision and their dependencies, as installed for this interpreter, into one folder.

    python .ci/torch-site.py FOLDER

A new venv with FOLDER on its path (a .pth file) finds them installed, so pip does not download and
unpack them again (5.6 GB with the CUDA libraries, over 8 minutes on a loaded 2-core machine), and
sees nothing else of this environment.  Used by .ci/wheel-smoke.
"""

import re
import sys
from importlib import metadata
from pathlib import Path

from packaging.requirements import Requirement


def closure(names):
    """The distributions ``names`` need, with the extras their requirements ask for (cuda-toolkit[...])."""
    seen, todo = {}, [(name, ()) for name in names]
    while todo:
        name, extras = todo.pop()
        name = re.sub(r"[-_.]+", "-", name).lower()
        if (name, extras) in seen:
            continue
        try:
            dist = metadata.distribution(name)
        except metadata.PackageNotFoundError:
            continue  # an optional dependency this environment lacks
        seen[name, extras] = dist
        for line in dist.requires or []:
            requirement = Requirement(line)
            marker = requirement.marker
            if marker is None or any(marker.evaluate({"extra": extra}) for extra in ("", *extras)):
                todo.append((requirement.name, tuple(sorted(requirement.extras))))
    return seen


target = Path(sys.argv[1])
target.mkdir(parents=True)
for dist in closure(["torch", "torchvision"]).values():
    base = Path(dist.locate_file(""))
    for top in {Path(f).parts[0] for f in dist.files or [] if not str(f).startswith("..")}:
        link = target / top
        if not link.exists():
            link.symlink_to(base / top)
print(len(list(target.iterdir())), "entries")
