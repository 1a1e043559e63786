"""kincal's one input/output layer: every file kincal reads or writes goes through it.

:mod:`~kincal.io.files` (inputs read once, atomic writes), :mod:`~kincal.io.json` (the numpy-to-JSON
converter, JSON and TOML inputs), :mod:`~kincal.io.csv`, :mod:`~kincal.io.numbers` (the strict number
syntax) and :mod:`~kincal.io.output` (the output policy of every command).  The layer imports nothing
of kincal but :mod:`kincal.errors` (its refusals are :class:`~kincal.errors.InputError`: exit 2 on the
command line), so every layer may use it.  Import the submodules; this package itself imports nothing.
"""
