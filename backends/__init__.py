"""Backends shipped with netdsl (installed as ``netdsl.backends``); third parties register theirs
under the ``netdsl.backends`` entry-point group."""
