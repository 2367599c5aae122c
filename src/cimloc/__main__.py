import logging
import os
import sys

from cimloc.cli import main

rc = main()
if rc >= 128:
    # Ended by a signal (130 SIGINT, 143 SIGTERM), already cleaned up and reported in one line. Leave now: a
    # KeyboardInterrupt that surfaced inside a C-level call leaves a flag by which `python -m` would turn any exit
    # status into death by SIGINT (-2).
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(rc)
sys.exit(rc)
