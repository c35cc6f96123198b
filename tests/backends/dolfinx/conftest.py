"""DOLFINx backend tests. Where DOLFINx is not importable the test modules skip themselves
(`pytest.importorskip`), except when the environment variable CI is set: then this conftest
stops the run, so a CI that forgot scripts/setup_dolfinx.sh cannot pass by skipping."""

from __future__ import annotations

import os

import h5py  # noqa: F401  (a registry h5py must be imported before Debian's dolfinx)

try:
    import dolfinx  # noqa: F401
except ImportError as err:
    if os.environ.get("CI"):
        raise ImportError(f"CI is set but DOLFINx is not importable ({err}); run "
                          "scripts/setup_dolfinx.sh and test with .venv-dolfinx/bin/python") \
            from err
