"""``python -m rgpc_ros.cli …``: the ``rgpc`` command (where the console script is not on the
PATH)."""

from . import main_exit

main_exit()
