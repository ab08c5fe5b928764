"""`needs` turns a missing package of an extra into the line naming the extra, and nothing else."""

from __future__ import annotations

import argparse
import sys

import pytest

from coop_fc.cli import command_name, run_verb
from coop_fc.extras import MissingExtraError, needs, require


def test_a_missing_package_of_the_extra_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyulog", None)
    with pytest.raises(MissingExtraError, match=r"^needs pyulog: pip install 'coop-fc\[ulog\]'$"):
        require("ulog")
    with pytest.raises(MissingExtraError), needs("ulog"):
        import pyulog.core  # noqa: F401


def test_another_missing_module_is_raised_as_it_is():
    # a module that is no package of the extra (a typo, a broken install) is not hidden
    with pytest.raises(ModuleNotFoundError, match="no_such_module"), needs("plot"):
        import no_such_module  # type: ignore[import-not-found]  # noqa: F401


@pytest.mark.parametrize(("args", "name"), [
    (argparse.Namespace(verb="log", log_verb="plot"), "coop-fc log plot"),
    (argparse.Namespace(verb="demo"), "coop-fc demo"),
    (argparse.Namespace(), "coop-fc"),
])
def test_the_command_is_named_with_its_action(args, name):
    assert command_name(args) == name


def test_a_verb_stopped_by_a_missing_extra_exits_2_with_one_line(capsys):
    def verb(_args):
        raise MissingExtraError("matplotlib", "plot")

    assert run_verb(verb, argparse.Namespace(verb="log", log_verb="plot")) == 2
    assert capsys.readouterr().err == "coop-fc log plot: needs matplotlib: pip install " \
        "'coop-fc[plot]'\n"
