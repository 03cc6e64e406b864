"""
The parameters: declared once as data, validated, and read from ROS 2 parameters files.

:mod:`.tables` declares every key, :mod:`.validation` checks values against it,
:mod:`.records` holds the validated configuration the core and the cycle take,
:mod:`.file` reads parameters files as rcl does (the only module that imports YAML,
loaded only when a file is read) and :mod:`.share` finds the installed ``config/``.
"""
