import sys

from rosdrill.cli import main

sys.exit(main())
