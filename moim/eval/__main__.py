"""``python -m moim.eval``: see :mod:`moim.eval.cli`."""

from moim.cli import exit_with
from moim.eval.cli import main

exit_with(main())
