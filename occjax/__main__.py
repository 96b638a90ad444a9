import sys

from occjax.cli import main

sys.exit(main())
