import sys

from shadowmatch.cli import main

sys.exit(main())
