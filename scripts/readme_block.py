"""Replaces a generated block of README.md: the text between `<!-- TAG:` and `<!-- /TAG -->`,
or, the first time, the placeholder word."""
import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def replace_block(tag, block, placeholder):
    path = os.path.join(ROOT, "README.md")
    readme = open(path).read()
    if f"<!-- {tag}:" in readme:
        readme = re.sub(rf"<!-- {tag}:.*?<!-- /{tag} -->", lambda _: block, readme, flags=re.S)
    else:
        readme = readme.replace(placeholder, block)
    open(path, "w").write(readme)
