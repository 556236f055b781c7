"""``python -m moim.eval``: see :mod:`moim.eval.cli`."""

import sys

from moim.eval.cli import main

sys.exit(main())
