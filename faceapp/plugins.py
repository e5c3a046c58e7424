"""The one plugin manager, and the registries built from it.

Built-in plugins and third-party plugins are found the same way: through the ``faceapp`` entry-point
group.  Names in ``FACEAPP_DISABLE_PLUGINS`` (comma separated, entry-point names) are blocked before
loading.  A plugin that fails to import is recorded in :attr:`Registries.failures` and reported by
the CLI (stderr and ``faceapp plugins``) and the GUI (a dialog), never dropped silently.
"""
from __future__ import annotations

import importlib.metadata as importlib_metadata
import os
import traceback
from dataclasses import dataclass, field
from typing import Any, Generic, Iterator, TypeVar

import pluggy

from faceapp import PROJECT_NAME, hookspecs
from faceapp.util.errors import DuplicateNameError, HeadFileError, UserError

T = TypeVar("T")

KINDS: dict[str, str] = {
    "heads": "faceapp_heads",
    "transports": "faceapp_transports",
    "frame_sources": "faceapp_frame_sources",
    "extractors": "faceapp_feature_extractors",
    "regressors": "faceapp_regressors",
}
"""Registry name -> hook that fills it."""


@dataclass(frozen=True)
class PluginFailure:
    """A plugin (or user head file) that could not be loaded, and why."""

    name: str
    source: str
    error: str
    detail: str = ""


@dataclass
class Entry(Generic[T]):
    """One registered contribution and where it came from."""

    name: str
    item: T
    plugin: str
    package: str
    version: str


class Registry(Generic[T]):
    """Contributions of one kind, keyed by name; duplicates are refused."""

    def __init__(self, kind: str):
        self.kind = kind
        self._entries: dict[str, Entry[T]] = {}

    def add(self, item: T, plugin: str, package: str = "", version: str = "") -> None:
        name = getattr(item, "name", None)
        if not isinstance(name, str) or not name:
            raise UserError(f"plugin {plugin!r} contributed a {self.kind} entry without a name: {item!r}")
        if name in self._entries:
            old = self._entries[name]
            raise DuplicateNameError(
                f"duplicate {self.kind} name {name!r}: contributed by {_source(old.plugin, old.package)} "
                f"and by {_source(plugin, package)}; rename one or disable a plugin with "
                f"FACEAPP_DISABLE_PLUGINS"
            )
        self._entries[name] = Entry(name, item, plugin, package, version)

    def get(self, name: str) -> T:
        try:
            return self._entries[name].item
        except KeyError:
            known = ", ".join(sorted(self._entries)) or "none"
            raise UserError(f"unknown {self.singular} {name!r}; known: {known}") from None

    def entry(self, name: str) -> Entry[T]:
        self.get(name)
        return self._entries[name]

    @property
    def singular(self) -> str:
        return {"heads": "head", "transports": "transport", "frame_sources": "camera kind",
                "extractors": "extractor", "regressors": "regressor"}.get(self.kind, self.kind)

    def names(self) -> list[str]:
        return list(self._entries)

    def entries(self) -> list[Entry[T]]:
        return list(self._entries.values())

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[T]:
        return (e.item for e in self._entries.values())

    def __len__(self) -> int:
        return len(self._entries)


def _source(plugin: str, package: str) -> str:
    return f"plugin {plugin!r} (package {package})" if package else f"plugin {plugin!r}"


@dataclass
class Registries:
    """Everything the loaded plugins contribute, one registry per kind."""

    manager: pluggy.PluginManager
    heads: Registry = field(default_factory=lambda: Registry("heads"))
    transports: Registry = field(default_factory=lambda: Registry("transports"))
    frame_sources: Registry = field(default_factory=lambda: Registry("frame_sources"))
    extractors: Registry = field(default_factory=lambda: Registry("extractors"))
    regressors: Registry = field(default_factory=lambda: Registry("regressors"))
    failures: list[PluginFailure] = field(default_factory=list)

    def registry(self, kind: str) -> Registry:
        return getattr(self, kind)


def disabled_plugins() -> set[str]:
    """Plugin names blocked by ``FACEAPP_DISABLE_PLUGINS``."""
    raw = os.environ.get("FACEAPP_DISABLE_PLUGINS", "")
    return {p.strip() for p in raw.split(",") if p.strip()}


class PluginManager(pluggy.PluginManager):
    """pluggy's manager plus which distribution provided each entry-point plugin (for listings)."""

    def __init__(self) -> None:
        super().__init__(PROJECT_NAME)
        self.distributions: dict[str, Any] = {}


def create_manager(load_entrypoints: bool = True) -> tuple[PluginManager, list[PluginFailure]]:
    """Build the plugin manager: hookspecs, blocked names, entry points, then ``check_pending``.

    Entry points are loaded one at a time (rather than with ``load_setuptools_entrypoints``) so that
    one broken plugin is reported and the others still load.
    """
    pm = PluginManager()
    pm.add_hookspecs(hookspecs)
    for name in disabled_plugins():
        pm.set_blocked(name)
    failures: list[PluginFailure] = []
    if load_entrypoints:
        for dist, ep in _entry_points():
            if pm.get_plugin(ep.name) or pm.is_blocked(ep.name):
                continue
            try:
                plugin = ep.load()
            except Exception as exc:  # noqa: BLE001 - any import error must be reported
                failures.append(PluginFailure(ep.name, _dist_label(dist), f"{type(exc).__name__}: {exc}",
                                              traceback.format_exc()))
                continue
            pm.register(plugin, name=ep.name)
            pm.distributions[ep.name] = dist
    pm.check_pending()
    return pm, failures


def _entry_points() -> list[tuple[Any, Any]]:
    """``faceapp`` entry points, faceapp's own first, then the others by distribution name, so the
    order (and which of two duplicates is kept) does not depend on sys.path order."""
    found = []
    for dist in importlib_metadata.distributions():
        for ep in dist.entry_points:
            if ep.group == PROJECT_NAME:
                name = (dist.metadata["Name"] or "").lower()
                found.append(((name != PROJECT_NAME, name, ep.name), dist, ep))
    found.sort(key=lambda t: t[0])
    return [(dist, ep) for _, dist, ep in found]


def _dist_label(dist: Any) -> str:
    try:
        return f"{dist.metadata['Name']} {dist.version}"
    except Exception:  # noqa: BLE001
        return "unknown distribution"


def plugin_package(pm: pluggy.PluginManager, plugin_name: str) -> tuple[str, str]:
    """(distribution name, version) that provided a registered plugin, or its module name."""
    dist = getattr(pm, "distributions", {}).get(plugin_name)
    if dist is not None:
        return dist.metadata["Name"], dist.version
    plugin = pm.get_plugin(plugin_name)
    module = getattr(plugin, "__name__", type(plugin).__module__)
    return str(module), ""


def build_registries(pm: pluggy.PluginManager | None = None,
                     failures: list[PluginFailure] | None = None,
                     user_heads: bool = True) -> Registries:
    """Call every hook once and gather the contributions into registries.

    A plugin whose hook raises is reported as a failure, like one that fails to import; so is a
    contribution whose name is taken already (the first one stays).  Head files in the user's config
    folder are added last; a broken one is a failure, not a crash.
    """
    if pm is None:
        pm, failures = create_manager()
    reg = Registries(manager=pm, failures=list(failures or []))
    for kind, hook_name in KINDS.items():
        registry = reg.registry(kind)
        for plugin_name, plugin in pm.list_name_plugin():
            impl = getattr(plugin, hook_name, None)
            if impl is None or pm.is_blocked(plugin_name):
                continue
            package, version = plugin_package(pm, plugin_name)
            try:
                items = impl()
            except UserError as exc:
                reg.failures.append(PluginFailure(plugin_name, package, str(exc)))
                continue
            except Exception as exc:  # noqa: BLE001
                reg.failures.append(PluginFailure(plugin_name, package, f"{hook_name} raised "
                                                  f"{type(exc).__name__}: {exc}", traceback.format_exc()))
                continue
            for item in items or []:
                try:
                    registry.add(item, plugin_name, package, version)
                except UserError as exc:  # a duplicate keeps the first and is reported
                    reg.failures.append(PluginFailure(plugin_name, package, str(exc)))
    if user_heads:
        _add_user_heads(reg)
    return reg


def _add_user_heads(reg: Registries) -> None:
    from faceapp.hardware.head import load_head_file
    from faceapp.util.paths import user_heads_dir

    folder = user_heads_dir()
    if not folder.is_dir():
        return
    for path in sorted(folder.glob("*.toml")):
        try:
            head = load_head_file(path)
        except HeadFileError as exc:
            reg.failures.append(PluginFailure(path.name, str(path), str(exc)))
            continue
        try:
            reg.heads.add(head, plugin=f"user:{path.name}", package=str(path))
        except UserError as exc:
            reg.failures.append(PluginFailure(path.name, str(path), str(exc)))


_cached: Registries | None = None


def registries(refresh: bool = False) -> Registries:
    """The process-wide registries, built on first use."""
    global _cached
    if _cached is None or refresh:
        _cached = build_registries()
    return _cached


def set_registries(reg: Registries | None) -> None:
    """Replace the process-wide registries (tests register plugins on their own manager)."""
    global _cached
    _cached = reg

