"""Write the app's OpenAPI document: ``python -m service.openapi_export openapi/openapi.json``."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from service.app import create_app
from service.settings import Settings


def render() -> str:
    """The OpenAPI document as stable JSON text (independent of the local environment)."""
    app = create_app(Settings(storage_dir=Path("/tmp/treeskel-openapi"), cors_origins=[]))
    return json.dumps(app.openapi(), indent=2, sort_keys=True) + "\n"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m service.openapi_export OUT.json", file=sys.stderr)
        return 2
    Path(argv[0]).write_text(render())
    return 0


if __name__ == "__main__":
    sys.exit(main())
