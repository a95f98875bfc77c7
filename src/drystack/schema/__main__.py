"""Print the schemas as Markdown: ``python -m drystack.schema > docs/plan-format.md``."""

import sys

from drystack.schema.docs import render_document

sys.stdout.buffer.write(render_document().encode("utf-8"))
