import sys

from hydropin.apps.cli import main

sys.exit(main())
