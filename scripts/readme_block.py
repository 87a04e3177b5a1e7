"""Replaces a generated block of README.md or docs/EXPERIMENTS.md (the lab notebook): the text
between `<!-- TAG:` and `<!-- /TAG -->` in whichever of the two holds it, or, the first time,
the placeholder word. Image links written as `docs/NAME` are made relative to the file."""
import os
import re
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FILES = ("README.md", os.path.join("docs", "EXPERIMENTS.md"))


def replace_block(tag, block, placeholder):
    for name in FILES:
        path = os.path.join(ROOT, name)
        text = open(path).read()
        if os.path.dirname(name) == "docs":
            block = block.replace("](docs/", "](")
        if f"<!-- {tag}:" in text:
            text = re.sub(rf"<!-- {tag}:.*?<!-- /{tag} -->", lambda _: block, text, flags=re.S)
        elif placeholder in text:
            text = text.replace(placeholder, block)
        else:
            continue
        open(path, "w").write(text)
        return
    print(f"error: no block {tag} (nor its placeholder {placeholder}) in {' or '.join(FILES)}", file=sys.stderr)
    sys.exit(2)
