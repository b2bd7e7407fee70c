"""``python -m ffplan``: the command line."""
import sys

from ffplan.planner.cli.main import main

if __name__ == "__main__":
    sys.exit(main())
