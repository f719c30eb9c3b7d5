import sys

from robotnav.cli import main

sys.exit(main())
