"""`python -m dqpid` is the `dqpid` command."""

import sys

from dqpid.cli import main

sys.exit(main())
