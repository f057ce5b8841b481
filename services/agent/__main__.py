"""`python -m dqpid.services.agent ...`: the agent service (see service.py)."""

import sys

from dqpid.services.agent.service import main

sys.exit(main())
