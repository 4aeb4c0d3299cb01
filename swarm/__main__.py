import sys

from swarm.app.cli import main

sys.exit(main())
