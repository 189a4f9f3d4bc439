import sys

from hydropin.cli import main

sys.exit(main())
