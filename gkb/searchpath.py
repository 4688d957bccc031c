"""Adds the config directories of installed gkb plugins to the gkb app's Hydra search path.

Each plugin's ``gkb_config_search_paths`` hook names its entries (``pkg://...``), so that a
backend's ``sim/<name>.yaml`` is an option of the ``sim`` group: ``gkb +sim=<name>``. The app
registers this Hydra plugin itself (:func:`register`), so it works the same from a wheel, an
editable install or a source tree, where Hydra's own ``hydra_plugins`` scan may not look.
"""

from hydra.core.config_search_path import ConfigSearchPath
from hydra.plugins.search_path_plugin import SearchPathPlugin


class GkbSearchPathPlugin(SearchPathPlugin):
    def manipulate_search_path(self, search_path: ConfigSearchPath) -> None:
        from gkb.resources import conf_dir

        ours = str(conf_dir())
        if not any(e.provider == "main" and str(e.path).endswith(ours) for e in search_path.get_path()):
            return  # another Hydra app in the same environment
        from gkb.plugins import config_search_paths

        for path in config_search_paths():
            search_path.append(provider="gkb-plugin", path=path)


def register() -> None:
    from hydra.core.plugins import Plugins

    Plugins.instance().register(GkbSearchPathPlugin)
