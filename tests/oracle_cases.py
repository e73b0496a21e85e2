"""Hand-written oracle cases (spec §5): a task, a scene, and the plan a careful person writes."""

from __future__ import annotations

from household_scenes import obj, scene

FAIL = ["task_fail(task_fail)"]

# (task, scene, the plan a careful person writes for it). Agent at the default (0.5, 1.0).
CASES = [
    # 1: both near / both far / bowl near the cup / cup without water / bowl already full
    (
        "pour_cup_into_bowl",
        scene(obj("cup", (0.5, 0.9), content="water"), obj("bowl", (0.55, 0.85))),
        ["grasp(cup)", "pour_into(bowl)", "place_back(cup)"],
    ),
    (
        "pour_cup_into_bowl",
        scene(obj("cup", (0.2, 0.3), content="water"), obj("bowl", (0.8, 0.3))),
        ["move_to(cup)", "grasp(cup)", "move_to(bowl)", "pour_into(bowl)", "place_back(cup)"],
    ),
    (
        "pour_cup_into_bowl",
        scene(obj("cup", (0.2, 0.3), content="water"), obj("bowl", (0.3, 0.35))),
        ["move_to(cup)", "grasp(cup)", "pour_into(bowl)", "place_back(cup)"],
    ),
    ("pour_cup_into_bowl", scene(obj("cup", (0.5, 0.9)), obj("bowl", (0.55, 0.85))), FAIL),
    (
        "pour_cup_into_bowl",
        scene(obj("cup", (0.5, 0.9), content="water"), obj("bowl", (0.6, 0.9), content="water")),
        FAIL,
    ),
    # 2: pot nearer (cold, lid closed) / dispenser nearer (on, lid open) / only the pot usable
    (
        "make_tea",
        scene(
            obj("cup", (0.45, 0.9)),
            obj("tea_box", (0.3, 0.3), content="tea"),
            obj("pot", (0.35, 0.35), content="water"),
            obj("water_dispenser", (0.9, 0.2), content="water"),
        ),
        [
            "grasp(cup)",
            "move_to(tea_box)",
            "open(tea_box)",
            "grasp(tea_box)",
            "pour_into(cup)",
            "place_back(tea_box)",
            "heat(pot)",
            "grasp(pot)",
            "pour_into(cup)",
            "place_back(pot)",
            "hold(cup)",
        ],
    ),
    (
        "make_tea",
        scene(
            obj("cup", (0.1, 0.2), content="water"),
            obj("tea_box", (0.2, 0.2), content="tea", lid="open"),
            obj("water_dispenser", (0.5, 0.3), content="water", power="on"),
            obj("pot", (0.9, 0.8), content="water", temperature="hot"),
        ),
        [
            "move_to(cup)",
            "grasp(cup)",
            "pour_away(water)",
            "grasp(tea_box)",
            "pour_into(cup)",
            "place_back(tea_box)",
            "move_to(water_dispenser)",
            "pour_into(cup)",
            "hold(cup)",
        ],
    ),
    (
        "make_tea",
        scene(
            obj("cup", (0.45, 0.9)),
            obj("tea_box", (0.55, 0.9), content="tea", lid="open"),
            obj("water_dispenser", (0.6, 0.85), content="empty"),
            obj("pot", (0.2, 0.2), content="water", temperature="hot"),
        ),
        [
            "grasp(cup)",
            "grasp(tea_box)",
            "pour_into(cup)",
            "place_back(tea_box)",
            "move_to(pot)",
            "grasp(pot)",
            "pour_into(cup)",
            "place_back(pot)",
            "hold(cup)",
        ],
    ),
    (
        "make_tea",
        scene(obj("cup", (0.45, 0.9)), obj("tea_box", (0.3, 0.3)), obj("pot", (0.3, 0.4))),
        FAIL,
    ),
    # 3: the pot is nearer, but this task takes the dispenser / no dispenser
    (
        "make_tea_dispenser",
        scene(
            obj("cup", (0.5, 0.9)),
            obj("tea_box", (0.6, 0.85), content="tea", lid="open"),
            obj("pot", (0.55, 0.95), content="water"),
            obj("water_dispenser", (0.5, 0.2), content="water"),
        ),
        [
            "grasp(cup)",
            "grasp(tea_box)",
            "pour_into(cup)",
            "place_back(tea_box)",
            "move_to(water_dispenser)",
            "turn_on(water_dispenser)",
            "pour_into(cup)",
            "hold(cup)",
        ],
    ),
    (
        "make_tea_dispenser",
        scene(
            obj("cup", (0.5, 0.9)),
            obj("tea_box", (0.6, 0.85), content="tea"),
            obj("pot", (0.55, 0.95), content="water"),
        ),
        FAIL,
    ),
    # 4: eraser near, board far / eraser far, board near it / no board
    (
        "clean_board",
        scene(obj("eraser", (0.45, 0.9)), obj("board", (0.5, 0.3))),
        ["grasp(eraser)", "move_to(board)", "clean(board)", "place_back(eraser)"],
    ),
    (
        "clean_board",
        scene(obj("eraser", (0.1, 0.1)), obj("board", (0.25, 0.15))),
        ["move_to(eraser)", "grasp(eraser)", "clean(board)", "place_back(eraser)"],
    ),
    ("clean_board", scene(obj("eraser", (0.1, 0.1))), FAIL),
    # 5: the pot nearer (already hot) / the dispenser near the cup (off) / nothing to pour
    (
        "get_hot_water",
        scene(
            obj("cup", (0.5, 0.9), content="water"),
            obj("pot", (0.3, 0.5), content="water", temperature="hot"),
            obj("water_dispenser", (0.8, 0.3), content="water"),
        ),
        [
            "grasp(cup)",
            "pour_away(water)",
            "move_to(pot)",
            "grasp(pot)",
            "pour_into(cup)",
            "place_back(pot)",
            "hold(cup)",
        ],
    ),
    (
        "get_hot_water",
        scene(
            obj("cup", (0.8, 0.2)),
            obj("water_dispenser", (0.9, 0.3), content="water"),
            obj("pot", (0.2, 0.8), content="water"),
        ),
        ["move_to(cup)", "grasp(cup)", "turn_on(water_dispenser)", "pour_into(cup)", "hold(cup)"],
    ),
    (
        "get_hot_water",
        scene(obj("cup", (0.5, 0.9)), obj("pot", (0.3, 0.5)), obj("water_dispenser", (0.8, 0.3))),
        FAIL,
    ),
    # 6: the dispenser is nearer but the task names the pot / the pot is empty
    (
        "get_hot_water_pot",
        scene(
            obj("cup", (0.5, 0.9)),
            obj("water_dispenser", (0.6, 0.9), content="water"),
            obj("pot", (0.2, 0.2), content="water"),
        ),
        [
            "grasp(cup)",
            "move_to(pot)",
            "heat(pot)",
            "grasp(pot)",
            "pour_into(cup)",
            "place_back(pot)",
            "hold(cup)",
        ],
    ),
    (
        "get_hot_water_pot",
        scene(
            obj("cup", (0.5, 0.9)),
            obj("water_dispenser", (0.6, 0.9), content="water"),
            obj("pot", (0.2, 0.2)),
        ),
        FAIL,
    ),
    # 7: the dispenser nearer (cold water is fine) / only the pot / no cup
    (
        "pour_water",
        scene(
            obj("cup", (0.3, 0.3), content="water"),
            obj("water_dispenser", (0.4, 0.35), content="water"),
            obj("pot", (0.35, 0.6), content="water"),
        ),
        ["move_to(cup)", "grasp(cup)", "pour_away(water)", "pour_into(cup)", "hold(cup)"],
    ),
    (
        "pour_water",
        scene(obj("cup", (0.5, 0.9)), obj("pot", (0.8, 0.2), content="water")),
        [
            "grasp(cup)",
            "move_to(pot)",
            "grasp(pot)",
            "pour_into(cup)",
            "place_back(pot)",
            "hold(cup)",
        ],
    ),
    ("pour_water", scene(obj("pot", (0.8, 0.2), content="water")), FAIL),
    # 8: the pot near the cup / the pot empty
    (
        "pour_water_pot",
        scene(obj("cup", (0.2, 0.5)), obj("pot", (0.3, 0.55), content="water")),
        [
            "move_to(cup)",
            "grasp(cup)",
            "grasp(pot)",
            "pour_into(cup)",
            "place_back(pot)",
            "hold(cup)",
        ],
    ),
    ("pour_water_pot", scene(obj("cup", (0.2, 0.5)), obj("pot", (0.3, 0.55))), FAIL),
    # 9: teapot far / teapot empty
    (
        "pour_tea_teapot",
        scene(obj("cup", (0.5, 0.9), content="water"), obj("teapot", (0.5, 0.2), content="tea")),
        [
            "grasp(cup)",
            "pour_away(water)",
            "move_to(teapot)",
            "grasp(teapot)",
            "pour_into(cup)",
            "place_back(teapot)",
            "hold(cup)",
        ],
    ),
    ("pour_tea_teapot", scene(obj("cup", (0.5, 0.9)), obj("teapot", (0.5, 0.2))), FAIL),
    # 10: both far, door closed / both near, door open / no clothes
    (
        "wash_clothes_machine",
        scene(obj("clothes", (0.2, 0.3)), obj("washing_machine", (0.8, 0.7))),
        [
            "move_to(clothes)",
            "grasp(clothes)",
            "move_to(washing_machine)",
            "open(washing_machine)",
            "put_into(washing_machine)",
            "close(washing_machine)",
            "turn_on(washing_machine)",
        ],
    ),
    (
        "wash_clothes_machine",
        scene(obj("clothes", (0.45, 0.9)), obj("washing_machine", (0.6, 0.85), door="open")),
        [
            "grasp(clothes)",
            "put_into(washing_machine)",
            "close(washing_machine)",
            "turn_on(washing_machine)",
        ],
    ),
    ("wash_clothes_machine", scene(obj("washing_machine", (0.8, 0.7))), FAIL),
    # 11: far with the door open / near, door closed / no clothes inside
    (
        "wash_clothes_in_machine",
        scene(obj("washing_machine", (0.5, 0.3), content="clothes", door="open")),
        ["move_to(washing_machine)", "close(washing_machine)", "turn_on(washing_machine)"],
    ),
    (
        "wash_clothes_in_machine",
        scene(obj("washing_machine", (0.5, 0.85), content="clothes")),
        ["turn_on(washing_machine)"],
    ),
    (
        "wash_clothes_in_machine",
        scene(obj("washing_machine", (0.5, 0.85)), obj("clothes", (0.4, 0.9))),
        FAIL,
    ),
    # 12: clothes far, closet (closed) near them / clothes near, closet (open) far / no closet
    (
        "put_clothes_closet",
        scene(obj("clothes", (0.2, 0.3)), obj("closet", (0.3, 0.4))),
        ["move_to(clothes)", "grasp(clothes)", "open(closet)", "put_into(closet)", "close(closet)"],
    ),
    (
        "put_clothes_closet",
        scene(obj("clothes", (0.45, 0.9)), obj("closet", (0.8, 0.2), door="open")),
        ["grasp(clothes)", "move_to(closet)", "put_into(closet)", "close(closet)"],
    ),
    ("put_clothes_closet", scene(obj("clothes", (0.45, 0.9))), FAIL),
    # 13: the dispenser is nearer, the task names the (hot) pot / the pot is empty
    (
        "make_tea_pot",
        scene(
            obj("cup", (0.5, 0.9)),
            obj("tea_box", (0.45, 0.85), content="tea"),
            obj("water_dispenser", (0.55, 0.9), content="water", power="on"),
            obj("pot", (0.2, 0.3), content="water", temperature="hot"),
        ),
        [
            "grasp(cup)",
            "open(tea_box)",
            "grasp(tea_box)",
            "pour_into(cup)",
            "place_back(tea_box)",
            "move_to(pot)",
            "grasp(pot)",
            "pour_into(cup)",
            "place_back(pot)",
            "hold(cup)",
        ],
    ),
    (
        "make_tea_pot",
        scene(
            obj("cup", (0.5, 0.9)),
            obj("tea_box", (0.45, 0.85), content="tea"),
            obj("water_dispenser", (0.55, 0.9), content="water"),
            obj("pot", (0.2, 0.3)),
        ),
        FAIL,
    ),
    # 14: both far, already on / the dispenser empty
    (
        "get_hot_water_dispenser",
        scene(
            obj("cup", (0.8, 0.2), content="water"),
            obj("water_dispenser", (0.2, 0.8), content="water", power="on"),
        ),
        [
            "move_to(cup)",
            "grasp(cup)",
            "pour_away(water)",
            "move_to(water_dispenser)",
            "pour_into(cup)",
            "hold(cup)",
        ],
    ),
    (
        "get_hot_water_dispenser",
        scene(obj("cup", (0.8, 0.2)), obj("water_dispenser", (0.2, 0.8), power="on")),
        FAIL,
    ),
    # 15: both near / no dispenser
    (
        "pour_water_dispenser",
        scene(obj("cup", (0.5, 0.9)), obj("water_dispenser", (0.55, 0.85), content="water")),
        ["grasp(cup)", "pour_into(cup)", "hold(cup)"],
    ),
    (
        "pour_water_dispenser",
        scene(obj("cup", (0.5, 0.9)), obj("pot", (0.55, 0.85), content="water")),
        FAIL,
    ),
]
