"""The paper's published numbers (Chen et al., "Neural Task Planning with And-Or Graph
Representations"), copied from its LaTeX tables, so that `aogplan bench` can print ours
beside them. Percentages. The paper's numbers come from its own dataset (1,284 real images),
ours from the synthetic household benchmark: the comparison is of shape, not of value.
"""

from __future__ import annotations

ACTION_CLASSES = (
    "move_to",
    "grasp",
    "place_back",
    "pour_into",
    "open",
    "pour_away",
    "hold",
    "heat",
    "close",
    "turn_on",
    "clean",
    "put_into",
    "task_fail",
)
OBJECT_CLASSES = (
    "cup",
    "pot",
    "water_dispenser",
    "tea_box",
    "water",
    "bowl",
    "eraser",
    "board",
    "washing_machine",
    "teapot",
    "clothes",
    "closet",
    "task_fail",
)

# Table I: per class, then overall (the last number).
TABLE_I_ACTIONS = {
    "NN": (88.0, 70.4, 36.3, 36.8, 54.3, 61.4, 71.2, 30.0, 39.4, 42.1, 93.8, 43.0, 32.9, 63.9),
    "MLP": (98.4, 93.9, 86.9, 87.1, 92.1, 100.0, 96.8, 88.6, 83.3, 100.0, 93.8, 87.0, 90.4, 93.5),
    "RNN": (98.6, 96.0, 94.6, 95.6, 76.4, 95.3, 97.2, 92.8, 72.7, 100.0, 100.0, 78.0, 94.5, 95.6),
    "Ours w/o AOG": (
        98.6,
        95.8,
        93.6,
        93.0,
        87.1,
        95.3,
        96.9,
        87.9,
        97.0,
        100.0,
        87.5,
        94.0,
        79.5,
        95.4,
    ),
    "Ours w/ AOG": (
        97.9,
        97.0,
        95.6,
        95.7,
        89.3,
        89.8,
        95.4,
        93.8,
        93.9,
        100.0,
        93.8,
        84.0,
        95.9,
        96.1,
    ),
}
TABLE_I_OBJECTS = {
    "NN": (77.0, 47.2, 36.8, 74.8, 39.6, 96.0, 93.8, 97.9, 77.6, 31.2, 79.8, 57.1, 32.9, 65.2),
    "MLP": (97.8, 90.6, 94.4, 96.2, 89.7, 92.0, 92.7, 95.8, 97.8, 89.6, 87.9, 71.4, 91.8, 94.2),
    "RNN": (97.7, 94.5, 100.0, 96.2, 91.8, 98.7, 99.0, 100.0, 93.5, 92.2, 86.4, 79.8, 94.5, 95.6),
    "Ours w/o AOG": (
        97.3,
        94.7,
        94.4,
        95.5,
        90.2,
        100.0,
        95.8,
        95.8,
        97.4,
        98.7,
        98.0,
        90.5,
        79.5,
        95.8,
    ),
    "Ours w/ AOG": (
        97.6,
        96.4,
        88.9,
        92.4,
        93.0,
        100.0,
        95.8,
        95.8,
        100.0,
        97.4,
        97.0,
        86.9,
        95.9,
        96.6,
    ),
}

# Table II: mean accuracy over the atomic actions.
TABLE_II = {"NN": 66.9, "MLP": 90.6, "RNN": 92.8, "Ours w/o AOG": 93.5, "Ours w/ AOG": 96.0}

# Table III: sequence accuracy, tasks 1-12, then overall.
TABLE_III = {
    "NN": (44.0, 12.9, 66.7, 81.2, 25.4, 35.7, 27.9, 42.0, 31.2, 42.1, 22.5, 35.7, 33.6),
    "MLP": (56.0, 67.7, 100.0, 84.4, 83.0, 86.7, 83.8, 85.3, 89.6, 97.4, 92.5, 53.6, 83.6),
    "RNN": (84.0, 71.0, 66.7, 93.8, 86.4, 90.2, 86.0, 86.0, 92.2, 97.4, 70.0, 25.0, 84.8),
    "Ours w/ self aug": (
        64.0,
        58.1,
        100.0,
        90.6,
        97.2,
        90.9,
        95.5,
        94.4,
        94.8,
        100.0,
        92.5,
        67.9,
        91.5,
    ),
    "Ours w/o AOG": (
        92.0,
        80.6,
        100.0,
        93.8,
        86.9,
        87.4,
        93.3,
        90.9,
        88.3,
        100.0,
        70.0,
        57.1,
        88.1,
    ),
    "Ours w/ AOG": (
        100.0,
        64.5,
        100.0,
        93.8,
        96.6,
        94.4,
        93.3,
        95.8,
        94.8,
        100.0,
        92.5,
        78.6,
        93.7,
    ),
}

# Table IV: unseen tasks 13, 14, 15, then overall.
TABLE_IV = {
    "Ours w/ self aug": (6.2, 84.6, 84.6, 70.0),
    "Ours w/o AOG": (0.0, 26.9, 30.8, 22.1),
    "Ours w/ AOG": (62.5, 92.3, 92.3, 85.3),
}
# The text of §VI-D: the AOG-LSTM itself on the unseen tasks.
AOG_LSTM_UNSEEN = 82.8

# Table V: sequence accuracy of the AOG-LSTM and the Action-LSTM, with and without the
# augmented (generated) set.
TABLE_V = {
    "AOG-LSTM w/o aug": 91.8,
    "AOG-LSTM w/ aug": 92.4,
    "Action-LSTM w/o aug": 88.1,
    "Action-LSTM w/ aug": 93.7,
}

# Table VI: curriculum learning.
TABLE_VI = {"Ours w/o CL": 92.9, "Ours w/ CL": 93.7}

# Table VII: predicting action and object independently vs one joint softmax.
TABLE_VII = {
    "Action-LSTM (joint)": 91.3,
    "Action-LSTM (condition)": 92.3,
    "Stacked LSTM (condition)": 92.6,
    "Action-LSTM": 93.7,
}
