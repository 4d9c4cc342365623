import sys

from twin.cli import main

if __name__ == "__main__":  # not when a helper process (a live view) imports the main module
    sys.exit(main())
