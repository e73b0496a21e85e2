"""Bad domain files produce errors that name the file, the node path and the problem."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from ml.domain.aog import AOG
from ml.domain.domain import Domain, load_domain
from ml.domain.errors import DomainError
from ml.household import DOMAIN_DIR, load_household

VOCAB = load_household().vocabulary


def write_domain(tmp_path: Path, aog_text: str) -> Path:
    shutil.copy(DOMAIN_DIR / "vocabulary.json", tmp_path / "vocabulary.json")
    (tmp_path / "tasks.aog").write_text(aog_text)
    return tmp_path


def test_the_bundled_files_load_and_round_trip_through_the_storage_form():
    domain = load_household()
    again = Domain.from_dict(json.loads(json.dumps(domain.to_dict())))
    assert again.hash() == domain.hash()
    assert [t.name for t in again.tasks.values()] == domain.task_names


def test_unknown_action_names_file_node_and_allowed(tmp_path):
    folder = write_domain(tmp_path, 'task 1 t "t" seen = O{ fly_to(cup) | task_fail(task_fail) }')
    with pytest.raises(DomainError) as err:
        load_domain(folder)
    msg = str(err.value)
    assert "tasks.aog" in msg and "t/root/root.0" in msg
    assert "unknown action 'fly_to'" in msg and "move_to" in msg


def test_unknown_object(tmp_path):
    folder = write_domain(tmp_path, 'task 1 t "t" seen = O{ grasp(spoon) | ε }')
    with pytest.raises(DomainError, match="unknown object 'spoon'; allowed: cup"):
        load_domain(folder)


def test_or_node_with_one_branch(tmp_path):
    folder = write_domain(tmp_path, 'task 1 t "t" seen = A[ grasp(cup), O{ grasp(pot) } ]')
    with pytest.raises(DomainError, match=r"t/root/root.1: an or-node needs at least 2 branches"):
        load_domain(folder)


def test_macro_cycle(tmp_path):
    text = 'Loop = A[ grasp(cup), Loop ]\ntask 1 t "t" seen = O{ Loop | ε }'
    with pytest.raises(DomainError, match="cycle in macros: Loop -> Loop"):
        load_domain(write_domain(tmp_path, text))


def test_duplicate_macro_and_syntax_error_name_the_line(tmp_path):
    text = "M = grasp(cup)\nM = grasp(pot)\n"
    with pytest.raises(DomainError, match="line 2: duplicate macro 'M'"):
        load_domain(write_domain(tmp_path, text))
    with pytest.raises(DomainError, match=r"line 1 \(end of file\): expected \]"):
        load_domain(write_domain(tmp_path, 'task 1 t "t" seen = A[ grasp(cup) '))


def aog_dict(nodes):
    return {"root": nodes[0]["id"], "nodes": nodes}


def test_storage_form_duplicate_id_cycle_and_unknown_child():
    leaf = {"id": "a", "type": "leaf", "action": "grasp", "object": "cup"}
    with pytest.raises(DomainError, match="duplicate node id 'a'"):
        AOG.from_dict(aog_dict([{"id": "r", "type": "and", "children": ["a"]}, leaf, leaf]), VOCAB)
    cyc = [
        {"id": "r", "type": "and", "children": ["b"]},
        {"id": "b", "type": "and", "children": ["r"]},
    ]
    with pytest.raises(DomainError, match="cycle: 'r' is its own ancestor"):
        AOG.from_dict(aog_dict(cyc), VOCAB, task="t")
    with pytest.raises(DomainError, match="unknown child id 'zz'"):
        AOG.from_dict(aog_dict([{"id": "r", "type": "and", "children": ["zz"]}]), VOCAB)
    shared = [
        {"id": "r", "type": "and", "children": ["a", "a"]},
        leaf,
    ]
    with pytest.raises(DomainError, match="more than one parent"):
        AOG.from_dict(aog_dict(shared), VOCAB)


def test_vocabulary_errors(tmp_path):
    folder = write_domain(tmp_path, 'task 1 t "t" seen = grasp(cup)')
    data = json.loads((folder / "vocabulary.json").read_text())
    data["classes"]["spaceship"] = {}
    (folder / "vocabulary.json").write_text(json.dumps(data))
    with pytest.raises(DomainError, match="scene class 'spaceship' is not an object"):
        load_domain(folder)
    (folder / "vocabulary.json").write_text("{not json")
    with pytest.raises(DomainError, match="vocabulary.json: invalid JSON"):
        load_domain(folder)


def test_a_folder_names_every_task_clash_with_both_places(tmp_path):
    from ml.domain.folder import check_domain_folder

    folder = write_domain(
        tmp_path,
        'task 3 t "t" seen = O{ grasp(cup) | ε }\ntask 2 v "v" seen = O{ grasp(cup) | ε }\n',
    )
    # read first (files in name order): more.aog
    (folder / "more.aog").write_text('task 2 t "again" seen = O{ grasp(pot) | ε }\n')
    checked = check_domain_folder(folder)
    problems = [str(p) for p in checked.problems]
    assert any(
        "tasks.aog:1:1: duplicate task name 't' (also" in p and "more.aog:1)" in p for p in problems
    ), problems
    assert any("tasks.aog:2:1: task v: number 2 is already task 't'" in p for p in problems)
    assert checked.domain is None
