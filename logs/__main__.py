import sys

from swarm.cli import main

sys.exit(main(sys.argv[1:] or ["record", "--help"]))
