"""Run the fleet: ``python launch.py [SCENARIO] [options]`` is ``fleet run``."""

import sys

from fleet.cli import main

if __name__ == "__main__":
    sys.exit(main(["run", *sys.argv[1:]]))
