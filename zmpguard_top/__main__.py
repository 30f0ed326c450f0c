"""``python -m zmpguard``: the ``zmpguard`` command."""

from zmpguard.cli.main import main

main(prog_name="zmpguard")
