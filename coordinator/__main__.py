import sys

from swarm.cli import main

sys.exit(main(["coordinator", *sys.argv[1:]]))
