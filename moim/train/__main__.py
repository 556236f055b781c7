"""``python -m moim.train [...]`` = ``moim train [...]``."""

import sys

from moim.cli import main

if __name__ == "__main__":
    sys.exit(main(["train", *sys.argv[1:]]))
