"""`aogplan domain validate | install | export | show` on a real SQLite file, through the CLI.

The domain is the garden one of benchmarks/domains/garden (other actions and objects than the
household's, a three-way or-node, two-parameter macros), copied so tests can edit it.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from sqlalchemy import func, select

from app.cli import main
from app.config import Settings, get_settings
from app.db import Database, upgrade
from app.models import Task, TaskVersion

GARDEN = Path(__file__).resolve().parents[1] / "benchmarks" / "domains" / "garden"


@pytest.fixture
def cli(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):  # type: ignore[no-untyped-def]
    url = f"sqlite:///{tmp_path / 'domain.db'}"
    monkeypatch.setenv("AOGPLAN_DATA_DIR", str(tmp_path / "var"))
    monkeypatch.setenv("AOGPLAN_DATABASE_URL", url)
    get_settings.cache_clear()
    database = Database(Settings(database_url=url, data_dir=tmp_path / "var").database_url)
    upgrade(database)
    yield database
    get_settings.cache_clear()
    database.dispose()


@pytest.fixture
def garden(tmp_path: Path) -> Path:
    folder = tmp_path / "garden"
    shutil.copytree(GARDEN, folder, ignore=shutil.ignore_patterns("*.py", "__pycache__"))
    return folder


def _versions(database: Database) -> dict[str, int]:
    with database.transaction(readonly=True) as session:
        return {n: v for n, v in session.execute(select(Task.name, Task.current_version))}


def test_validate_lists_every_problem_with_file_line_and_what_is_allowed(garden, capsys):
    text = (garden / "tasks.aog").read_text()
    text = text.replace("cut(hedge)", "chop(hedge)", 1).replace("sweep(leaves)", "sweep(leafs)", 1)
    text += '\ntask 11 broken "a task with a syntax error" seen =\n    A[ take(key) \n'
    (garden / "tasks.aog").write_text(text)
    vocab = json.loads((garden / "vocabulary.json").read_text())
    vocab["actions"].append("take")  # a duplicate
    (garden / "vocabulary.json").write_text(json.dumps(vocab, indent=1))

    assert main(["domain", "validate", str(garden)]) == 1
    err = capsys.readouterr().err
    assert "vocabulary.json" in err and "duplicate action 'take'" in err
    # The vocabulary is broken, so the AOG files are not checked against it yet: fix it.
    shutil.copy(GARDEN / "vocabulary.json", garden / "vocabulary.json")
    assert main(["domain", "validate", str(garden)]) == 1
    err = capsys.readouterr().err
    lines = text.splitlines()
    chop_line = next(i for i, line in enumerate(lines, 1) if "chop(hedge)" in line)
    col = lines[chop_line - 1].index("chop") + 1
    assert f"tasks.aog:{chop_line}:{col}: unknown action 'chop'; allowed: walk_to, take" in err
    assert "unknown object 'leafs'; allowed: watering_can" in err
    assert f"tasks.aog:{len(lines)}:17: expected ], found end of file" in err
    assert "3 problems" in err


def test_install_is_idempotent_and_a_changed_aog_is_a_new_version(cli, garden, capsys):
    assert main(["domain", "install", str(garden)]) == 0
    assert "10 tasks added" in capsys.readouterr().out
    first = _versions(cli)
    assert main(["domain", "install", str(garden)]) == 0
    assert "10 tasks unchanged" in capsys.readouterr().out
    assert _versions(cli) == first

    text = (garden / "tasks.aog").read_text()
    text = text.replace(
        "Task(A[ Carry(key, shed), unlock(shed), put_back(key) ])",
        "Task(A[ Carry(key, shed), O{ unlock(shed) | ε }, put_back(key) ])",
    )
    text += '\ntask 11 water_both "water the rose and the tomato" unseen =\n'
    text += "    Task(With(watering_can, A[ EmptyCan, GetWater, Go(rose), water(rose),\n"
    text += "         EmptyCan, GetWater, Go(tomato), water(tomato) ]))\n"
    (garden / "tasks.aog").write_text(text)
    assert main(["domain", "install", str(garden)]) == 0
    out = capsys.readouterr().out
    assert "1 tasks added: water_both" in out and "unlock_shed v2" in out
    assert _versions(cli) == {**first, "unlock_shed": 2, "water_both": 1}
    with cli.transaction(readonly=True) as session:
        assert session.scalar(select(func.count()).select_from(TaskVersion)) == 12


def test_a_task_missing_from_the_folder_is_refused_and_nothing_changes(cli, garden, capsys):
    assert main(["domain", "install", str(garden)]) == 0
    before = _versions(cli)
    text = (garden / "tasks.aog").read_text()
    start = text.index("task 10 tidy_up")
    (garden / "tasks.aog").write_text(text[:start].replace("fill(rain_barrel)", "fill(well)"))
    assert main(["domain", "install", str(garden)]) == 1
    err = capsys.readouterr().err
    assert "tasks the folder lacks: tidy_up" in err
    assert _versions(cli) == before  # the changed AOG of fill_can_barrel was not stored either


def test_another_domain_is_refused_naming_both_once_data_uses_the_first(cli, garden, capsys):
    from app.storage.domain import current_domain
    from app.storage.scenes import create_scene

    assert main(["domain", "install", str(garden)]) == 0
    with cli.transaction() as session:
        rose = {"class": "rose", "bbox": [0.1, 0.1, 0.1, 0.1]}
        create_scene(session, current_domain(session), objects=[rose])
    other = garden.parent / "orchard"
    shutil.copytree(garden, other)
    vocab = json.loads((other / "vocabulary.json").read_text())
    (other / "vocabulary.json").write_text(json.dumps({**vocab, "name": "orchard"}))
    assert main(["domain", "install", str(other)]) == 1
    err = capsys.readouterr().err
    assert "holds the domain 'garden' (1 scenes)" in err and "the domain 'orchard'" in err


def test_an_unused_household_domain_is_replaced(cli, garden, capsys):
    from app.storage.domain import install_domain
    from ml.household import load_household

    with cli.transaction() as session:
        install_domain(session, load_household())  # what a first `aogplan serve` does
    assert main(["domain", "install", str(garden)]) == 0
    assert "replaced the unused domain 'household'" in capsys.readouterr().out
    assert main(["domain", "show"]) == 0
    out = capsys.readouterr().out
    assert "domain 'garden'" in out and "water_rose v1 seen: 81 parses" in out
    assert "make_tea" not in out


def test_export_then_install_is_a_no_op(cli, garden, tmp_path, capsys):
    assert main(["domain", "install", str(garden)]) == 0
    out_dir = tmp_path / "exported"
    assert main(["domain", "export", str(out_dir)]) == 0
    assert sorted(p.name for p in out_dir.iterdir()) == ["tasks.aog", "vocabulary.json"]
    capsys.readouterr()
    assert main(["domain", "validate", str(out_dir)]) == 0
    assert main(["domain", "install", str(out_dir)]) == 0
    out = capsys.readouterr().out
    assert "0 tasks added" in out and "0 new AOG versions" in out and "vocabulary unchanged" in out


def test_vocabulary_removal_in_use_is_refused_naming_how_many(cli, garden, capsys):
    assert main(["domain", "install", str(garden)]) == 0
    vocab = json.loads((garden / "vocabulary.json").read_text())
    vocab["actions"].remove("sweep")
    (garden / "vocabulary.json").write_text(json.dumps(vocab))
    # The AOG files still use `sweep`: validation names the lines.
    assert main(["domain", "install", str(garden)]) == 1
    assert "unknown action 'sweep'" in capsys.readouterr().err
    # Extending is fine, and is stored.
    vocab["actions"].append("sweep")
    vocab["actions"].append("rake")
    vocab["classes"]["rose"]["soil"].append("flooded")
    (garden / "vocabulary.json").write_text(json.dumps(vocab))
    assert main(["domain", "install", str(garden)]) == 0
    assert "vocabulary extended" in capsys.readouterr().out


def test_commands_on_an_empty_database_say_what_to_do(cli, capsys):
    assert main(["domain", "show"]) == 1
    assert "aogplan domain install DIR" in capsys.readouterr().err


def test_macros_are_shared_by_the_folders_files(cli, garden, capsys):
    text = (garden / "tasks.aog").read_text()
    start = text.index("task 1 ")
    (garden / "macros.aog").write_text(text[:start])
    (garden / "tasks.aog").write_text(text[start:])
    assert main(["domain", "install", str(garden)]) == 0
    assert "10 tasks added" in capsys.readouterr().out
    (garden / "more.aog").write_text("Go(X) = O{ walk_to(X) | take(X) }\n")
    assert main(["domain", "validate", str(garden)]) == 1
    assert "macro Go is also defined, differently, in" in capsys.readouterr().err


def test_serve_with_a_domain_installs_it_into_an_empty_database(cli, garden, capsys):
    from app.cli.serve import _install_domain
    from app.storage.domain import domain_row

    _install_domain(get_settings(), garden)
    assert "10 tasks added" in capsys.readouterr().out
    with cli.transaction(readonly=True) as session:
        assert domain_row(session).name == "garden"
    assert main(["serve", "--demo", "--domain", str(garden)]) == 1
    assert "pick one" in capsys.readouterr().err
