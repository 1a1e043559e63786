"""kincal's one input/output layer: every file kincal reads or writes goes through it.

============================  ==================================================================
module                        what it holds
============================  ==================================================================
:mod:`kincal.io.files`        :func:`~kincal.io.files.read_input` (a file opened once, regular
                              files only, size counted while reading),
                              :func:`~kincal.io.files.atomic_write` /
                              :func:`~kincal.io.files.atomic_open` (temporary file, ``fsync``,
                              ``os.replace``; mode ``0o666`` less the umask)
:mod:`kincal.io.json`         :func:`~kincal.io.json.to_jsonable` (the numpy-to-JSON converter),
                              JSON and TOML inputs with a nesting limit
:mod:`kincal.io.csv`          CSV written through :func:`csv.writer`, read with named errors
                              (cell-length limit)
:mod:`kincal.io.output`       the output policy: the ``.kincal-output.json`` marker, ``--force``
                              replacing only kincal's folders, staged folders, one-file outputs
============================  ==================================================================

The layer imports nothing from the rest of kincal but :mod:`kincal.errors` (its refusals are
:class:`~kincal.errors.InputError`: exit 2 on the command line), so every layer may use it.
Import the submodules; this package itself imports nothing.
"""
