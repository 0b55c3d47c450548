"""``python -m kdqn_sumo.cli``: the same as the ``kdqn-sumo`` console script."""

from __future__ import annotations

import sys

from kdqn_sumo.cli import main

sys.exit(main())
