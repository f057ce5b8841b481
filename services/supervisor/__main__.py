"""`python -m dqpid.services.supervisor SCENARIO ...` is `dqpid run SCENARIO ...`."""

import sys

from dqpid.cli import main

sys.exit(main(["run", *sys.argv[1:]]))
