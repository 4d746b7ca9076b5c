import sys

from prl.cli import main

sys.exit(main())
