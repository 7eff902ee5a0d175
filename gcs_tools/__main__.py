"""``python -m gcs_tools``: see gcs_tools/cli.py and docs/gcs_tools.md."""

import sys

from gcs_tools.cli import main

sys.exit(main())
