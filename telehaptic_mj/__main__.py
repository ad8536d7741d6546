"""``python -m telehaptic_mj`` runs the ``telehaptic`` command."""

import sys

from telehaptic_mj.cli import main

sys.exit(main())
