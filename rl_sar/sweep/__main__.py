import sys

from rl_sar.sweep.cli import main

sys.exit(main())
