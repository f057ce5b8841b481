"""`python -m dqpid.services.logger`: run the MCAP logger (see service.py)."""

import sys

from dqpid.services.logger.service import main

sys.exit(main())
