"""``python -m moim.train [...]`` = ``moim train [...]``."""

import sys

from moim.cli import exit_with, main

if __name__ == "__main__":
    exit_with(main(["train", *sys.argv[1:]]))
