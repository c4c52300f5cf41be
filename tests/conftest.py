"""Shared helpers of the test suite."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")


def _registered_controllers():
    """Every registered controller (:func:`cacc_mpc.controllers.available_controllers`) as a
    pytest parameter. A config class with ``follows_target = False`` (a law that does not
    follow the car ahead, e.g. a radar-blind cruise control) is skipped with the reason: the
    following properties (gaps, collisions, the braking behind a stopping car) do not apply."""
    import pytest

    from cacc_mpc.controllers import available_controllers
    from cacc_mpc.controllers.base import CONTROLLERS

    params = []
    for name in available_controllers():
        config_cls = CONTROLLERS[name]  # the class: nothing is built at collection
        if getattr(config_cls, "follows_target", True) is False:
            reason = (
                f"{name}: {config_cls.__name__}.follows_target is False; it does not follow the car "
                "ahead, so the properties of following do not apply"
            )
            params.append(pytest.param(name, id=name, marks=pytest.mark.skip(reason=reason)))
        else:
            params.append(pytest.param(name, id=name))
    return params


def pytest_generate_tests(metafunc):
    """A test that takes ``registered_controller`` runs once per registered controller."""
    if "registered_controller" in metafunc.fixturenames:
        metafunc.parametrize("registered_controller", _registered_controllers())


def _own_result_cache():
    """Every test gets an empty result cache of its own (``CACC_MPC_CACHE_DIR``): ``cacc-mpc
    reproduce`` and ``docs`` cache the paper's runs in the user's cache folder by default,
    which a test must neither fill nor read from."""
    import pytest

    @pytest.fixture(autouse=True)
    def own_result_cache(tmp_path_factory, monkeypatch):
        monkeypatch.setenv("CACC_MPC_CACHE_DIR", str(tmp_path_factory.mktemp("result-cache")))

    return own_result_cache


own_result_cache = _own_result_cache()
