"""The project's data as the package carries it: ``dbc``, ``model`` and ``scenarios``.

In a checkout these are links to the top-level folders of the same names, where readers find
and edit them; a wheel or an sdist holds copies. Either way they are files on disk beside the
code, so ``importlib.resources.files("epc_hil.data") / "dbc"`` and ``epc_hil.paths`` find them
from any working directory.
"""
