"""``python -m zmpguard.cli``."""

from zmpguard.cli.main import main

main()
