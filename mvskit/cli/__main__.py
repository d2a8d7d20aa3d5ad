import sys

from mvskit.cli import main

sys.exit(main())
