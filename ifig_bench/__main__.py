import sys

from ifig_bench.cli import main

sys.exit(main())
