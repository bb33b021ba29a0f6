"""Hooks are called through pluggy: ``tryfirst``/``trylast`` and wrappers behave as pluggy
documents, a raising implementation is isolated, a misspelt hook is warned about, a name clash
refuses one item only, and a plugin's ``ocpkit_api``/``ocpkit_requires`` declarations are
enforced."""

from __future__ import annotations

import subprocess
import sys

import pytest

import ocpkit
from ocpkit.plugin import API_VERSION, PluginError, Section, hookimpl, override
from ocpkit.plugins import get_plugin_manager, registry
from ocpkit.postprocess import report_sections, result_metrics
from ocpkit.results import Result
from ocpkit.run import run_task
from ocpkit.task import load_task

OCPKIT = [sys.executable, "-m", "ocpkit.cli"]


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    out = tmp_path_factory.mktemp("dispatch") / "OUT"
    assert run_task(load_task("double-integrator"), out / "double-integrator", quiet=True).success
    return out


@pytest.fixture
def register():
    names = []

    def add(obj, name):
        ocpkit.register(obj, name=name)
        names.append(name)
        return obj

    yield add
    for n in names:
        if get_plugin_manager().get_plugin(n) is not None:
            ocpkit.unregister(n)
    registry()


def _ordered_plugins(calls: list[str]):
    """Four plugins for the metrics and report-section hooks: ``first`` (tryfirst), ``plain``,
    ``last`` (trylast) and ``wrap`` (a new-style wrapper that adds an answer of its own)."""

    def make(tag, **opts):
        class P:
            @hookimpl(**opts)
            def ocpkit_result_metrics(self, result, spec):
                calls.append(f"metrics:{tag}")
                return {f"m_{tag}": 1.0}

            @hookimpl(**opts)
            def ocpkit_report_sections(self, out, results):
                calls.append(f"sections:{tag}")
                return [Section(f"from {tag}", tag)]

        return P()

    class Wrap:
        @hookimpl(wrapper=True)
        def ocpkit_result_metrics(self, result, spec):
            calls.append("metrics:wrap-before")
            answers = yield
            calls.append(f"metrics:wrap-after {len(answers)}")
            return answers + [{"m_wrap": 2.0}]

        @hookimpl(wrapper=True)
        def ocpkit_report_sections(self, out, results):
            calls.append("sections:wrap-before")
            answers = yield
            calls.append("sections:wrap-after")
            return answers + [[Section("from wrap", "wrap")]]

    # registered so that plain pluggy order (last registered first) would differ from the
    # tryfirst/trylast order
    return [
        ("toy-first", make("first", tryfirst=True)),
        ("toy-plain", make("plain")),
        ("toy-last", make("last", trylast=True)),
        ("toy-wrap", Wrap()),
    ]


def test_metrics_and_sections_run_in_pluggys_documented_order(register, solved):
    calls: list[str] = []
    for name, p in _ordered_plugins(calls):
        register(p, name)
    res = Result.load(solved / "double-integrator")
    metrics = result_metrics(res)
    mine = [c for c in calls if c.startswith("metrics:")]
    assert mine == ["metrics:wrap-before", "metrics:first", "metrics:plain", "metrics:last", "metrics:wrap-after 3"]
    assert {k: metrics[k] for k in ("m_first", "m_plain", "m_last", "m_wrap")} == {
        "m_first": 1.0,
        "m_plain": 1.0,
        "m_last": 1.0,
        "m_wrap": 2.0,
    }
    sections, problems = report_sections(solved, {"double-integrator": res})
    mine = [c for c in calls if c.startswith("sections:")]
    assert mine == ["sections:wrap-before", "sections:first", "sections:plain", "sections:last", "sections:wrap-after"]
    titles = [s.title for s in sections if s.title.startswith("from ")]
    assert titles == ["from first", "from plain", "from last", "from wrap"] and not problems


def test_plain_registration_order_is_last_registered_first(register, solved):
    calls: list[str] = []

    def make(tag):
        class P:
            @hookimpl
            def ocpkit_result_metrics(self, result, spec):
                calls.append(tag)

        return P()

    register(make("a"), "toy-a")
    register(make("b"), "toy-b")
    result_metrics(Result.load(solved / "double-integrator"))
    assert [c for c in calls if c in "ab"] == ["b", "a"]


def test_a_raising_implementation_is_isolated_inside_the_pluggy_call(register, solved):
    calls: list[str] = []

    class Boom:
        @hookimpl(tryfirst=True)
        def ocpkit_result_metrics(self, result, spec):
            raise RuntimeError("boom")

    class Wrap:
        @hookimpl(wrapper=True)
        def ocpkit_result_metrics(self, result, spec):
            answers = yield
            calls.append(len(answers))
            return answers

    class Good:
        @hookimpl(trylast=True)
        def ocpkit_result_metrics(self, result, spec):
            return {"good": 1.0}

    register(Good(), "toy-good")
    register(Boom(), "toy-boom")
    register(Wrap(), "toy-wrap2")
    problems: list[str] = []
    got = result_metrics(Result.load(solved / "double-integrator"), problems)
    assert got["good"] == 1.0 and problems == ["toy-boom: ocpkit_result_metrics: RuntimeError: boom"]
    assert calls and calls[0] >= 1  # the wrapper saw the other answers, not an exception


def test_a_misspelt_hook_implementation_is_warned_about(register, capsys):
    class Typo:
        @hookimpl
        def ocpkit_result_metric(self, result, spec):  # misspelt: ocpkit_result_metrics
            return {"never": 1.0}

    register(Typo(), "toy-typo")
    err = capsys.readouterr().err
    assert (
        "ocpkit: warning: plugin 'toy-typo' implements 'ocpkit_result_metric', which is not an ocpkit hook "
        "(misspelt?); it is never called"
    ) in err
    assert len([ln for ln in err.splitlines() if "toy-typo" in ln]) == 1


BUILTIN_TERMS = {
    "effort": "terms",
    "regularization": "terms",
    "track-states": "terms",
    "track-outputs": "terms",
    "track-data": "terms",
}


def test_a_plugin_that_registers_effort_leaves_every_other_builtin_term_working(register, tmp_path, capsys):
    before = {n: e.plugin for n, e in registry().entries["objectives"].items()}
    assert len(before) >= 11 and all(before[n] == p for n, p in BUILTIN_TERMS.items())

    class MyEffort:
        pass

    class Clash:
        @hookimpl
        def ocpkit_objectives(self):
            return {"effort": MyEffort, "toy-own-term": MyEffort}

    register(Clash(), "toy-clash")
    reg = registry()
    after = {n: e.plugin for n, e in reg.entries["objectives"].items()}
    assert after == {**before, "toy-own-term": "toy-clash"}
    assert "toy-clash" not in reg.broken
    err = capsys.readouterr().err
    assert "plugin 'toy-clash': objective 'effort' is refused: plugin 'terms' registers it" in err
    # a task with the built-in effort and a built-in tracking term still solves
    task = load_task("double-integrator")
    assert [type(t).__name__ for _, t in task.problem.objectives][0] == "Effort"
    assert run_task(task, tmp_path / "o", quiet=True).success


def test_override_replaces_a_builtin_on_purpose(register, capsys):
    class MyEffort:
        pass

    class Over:
        @hookimpl
        def ocpkit_objectives(self):
            return {"effort": override(MyEffort)}

    register(Over(), "toy-over")
    e = registry().entries["objectives"]["effort"]
    assert e.factory is MyEffort and e.plugin == "toy-over" and e.overrides == "terms"
    assert registry().entries["objectives"]["regularization"].plugin == "terms"
    from ocpkit.cli import main

    capsys.readouterr()
    assert main(["plugins"]) == 0
    assert "effort                       plugin toy-over ((runtime), overrides plugin terms)" in capsys.readouterr().out


@pytest.mark.parametrize(
    "attrs, needle",
    [
        ({"ocpkit_requires": ("no-such-plugin",)}, "it requires plugin 'no-such-plugin', which is not installed"),
        ({"ocpkit_api": ">=2.0"}, f"it needs the ocpkit plugin API >=2.0, and this ocpkit has {API_VERSION}"),
        ({"ocpkit_api": "one point oh"}, "is not a version range"),
        ({"ocpkit_requires": "osim"}, "must be a sequence of plugin names"),
    ],
)
def test_a_runtime_plugin_whose_declarations_exclude_it_is_refused(attrs, needle):
    plugin = type("Declared", (), dict(attrs))()
    with pytest.raises(PluginError, match="plugin 'toy-declared' is not registered: ") as e:
        ocpkit.register(plugin, name="toy-declared")
    assert needle in str(e.value)
    assert get_plugin_manager().get_plugin("toy-declared") is None


def test_declarations_that_hold_register(register):
    class Fine:
        ocpkit_api = ">=1.0,<2"
        ocpkit_requires = ("osim", "terms")

        @hookimpl
        def ocpkit_objectives(self):
            return {"toy-declared-term": object}

    register(Fine(), "toy-fine")
    assert registry().entries["objectives"]["toy-declared-term"].plugin == "toy-fine"


def test_the_builtin_plugins_declare_what_they_require():
    """Every built-in plugin that imports another states it in ``ocpkit_requires`` (so a missing
    one is a one-line error naming both, not an ImportError)."""
    from test_plugin_contract import _plugin_graph

    pm = get_plugin_manager()
    packages = {name: getattr(pm.get_plugin(name), "__name__", "").split(".")[0] for name, _ in pm.list_name_plugin()}
    by_package = {pkg: name for name, pkg in packages.items()}
    for pkg, deps in _plugin_graph().items():
        if pkg not in by_package:
            continue
        declared = set(getattr(pm.get_plugin(by_package[pkg]), "ocpkit_requires", ()))
        needed = {by_package[d] for d in deps if d in by_package}
        assert needed <= declared, (pkg, sorted(needed - declared))


def test_an_entry_point_plugin_with_a_missing_requirement_is_disabled_naming_both(plugin_site):
    env = plugin_site(
        "from ocpkit.plugin import hookimpl\nocpkit_requires = ('probe-missing',)\n"
        "@hookimpl\ndef ocpkit_objectives():\n    return {'probe-term': object}\n",
        "probe-dep",
    )
    p = subprocess.run(OCPKIT + ["plugins"], capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stderr
    err = p.stderr.strip().splitlines()
    assert err == [
        "ocpkit: warning: plugin 'probe-dep' is disabled: it requires plugin 'probe-missing', which is not installed"
    ]
    assert "probe-term" not in p.stdout and "broken:\n  probe-dep" in p.stdout


def test_an_entry_point_plugin_registering_effort_leaves_the_builtins(plugin_site):
    """Found tried as a new user would: an entry-point plugin (discovered in any order) that
    registers ``effort`` once took all built-in terms down; now only its ``effort`` is refused."""
    env = plugin_site(
        "from ocpkit.plugin import hookimpl\n@hookimpl\ndef ocpkit_objectives():\n"
        "    return {'effort': object, 'probe-term': object}\n",
        "aaa-probe",
    )
    p = subprocess.run(OCPKIT + ["plugins"], capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stderr
    assert "plugin 'aaa-probe': objective 'effort' is refused: plugin 'terms' registers it" in p.stderr
    lines = {ln.split()[0]: ln for ln in p.stdout.splitlines() if ln.startswith("  ")}
    assert "plugin terms" in lines["effort"] and "plugin aaa-probe" in lines["probe-term"]
    assert all(f"plugin {owner}" in lines[n] for n, owner in BUILTIN_TERMS.items())
    assert "broken:" not in p.stdout
    assert "refused:\n  plugin 'aaa-probe': objective 'effort' is refused" in p.stdout
