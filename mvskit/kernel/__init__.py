"""The kernel: the vocabulary every other layer of mvskit speaks.

Inner layers, bottom to top (``lint-imports`` checks the order, see
``docs/architecture.md``): :mod:`~mvskit.kernel.records` (typed batch and stage records),
:mod:`~mvskit.kernel.errors` and :mod:`~mvskit.kernel.settings` (the base of every component
config), :mod:`~mvskit.kernel.interfaces` (the abstract components and their contract
vocabulary), :mod:`~mvskit.kernel.slots` (the one table of a network's slots),
:mod:`~mvskit.kernel.registry` (pluggy hooks, entry-point discovery, lookup) and
:mod:`~mvskit.kernel.config` (whole-run configs, presets, YAML, overrides).
"""
