import sys

from fallplan.cli import main

sys.exit(main())
