"""MkDocs hook (mkdocs.yml `hooks:`): publish the repository files that pages link to outside docs/.

The pages link to results kept in the repository, e.g. `../results/rope-shape/rope_shape.png`
from docs/simulator.md, so that the links work when the Markdown is read in the repository. A
strict build would reject them as missing from the docs folder; this hook adds every such
target that exists, and is not a Markdown page, to the site under `repository/` (the links are
rewritten to point there). A target that does not exist still fails `mkdocs build --strict`.
"""

from __future__ import annotations

import os
import posixpath
import re
from pathlib import Path

from mkdocs.structure.files import File, Files, InclusionLevel

# inline links and images: ](target) or ](target "title"); <img src="target">
_LINK = re.compile(r"\]\(\s*<?([^)\s>]+)>?(?:\s+[\"'][^)]*)?\)|<img[^>]*\ssrc=\"([^\"]+)\"")


def _targets(markdown: str) -> set[str]:
    found = set()
    for m in _LINK.finditer(markdown):
        target = (m.group(1) or m.group(2)).split("#", 1)[0].split("?", 1)[0]
        if target and "://" not in target and not target.startswith(("/", "mailto:")):
            found.add(target)
    return found


def on_files(files: Files, config) -> Files:
    docs = Path(os.path.abspath(config["docs_dir"]))
    repo = docs.parent
    for page in list(files.documentation_pages()):
        for target in _targets(page.content_string):
            uri = posixpath.normpath(posixpath.join(posixpath.dirname(page.src_uri), target))
            if not uri.startswith("../") or uri.endswith(".md"):
                continue
            path = Path(os.path.normpath(docs / uri))
            if not path.is_file() or repo not in path.parents:
                continue  # missing: left for the strict build to report
            if files.get_file_from_path(uri) is None:
                dest = "repository/" + path.relative_to(repo).as_posix()
                files.append(
                    File(
                        uri,
                        str(docs),
                        config["site_dir"],
                        config["use_directory_urls"],
                        dest_uri=dest,
                        inclusion=InclusionLevel.INCLUDED,
                    )
                )
    return files
