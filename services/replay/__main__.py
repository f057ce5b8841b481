"""`python -m dqpid.services.replay`: run the replay service (see service.py)."""

import sys

from dqpid.services.replay.service import main

sys.exit(main())
