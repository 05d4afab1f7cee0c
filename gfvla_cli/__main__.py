import sys

from gfvla_cli.main import console_main

sys.exit(console_main())
