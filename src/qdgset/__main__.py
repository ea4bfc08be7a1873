import sys

from qdgset.cli import main

sys.exit(main())
