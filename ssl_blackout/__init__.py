"""The project's top: the ``ssl-blackout`` command line (``ssl_blackout.cli``), above every layer
(perception < ssl_blackout_env < policies < hardware). Nothing in those layers imports it."""
