"""Dynamic supervision (paper Sec. "Feedback Controller in the Learning Loop").

During training only: a feedback controller turns ball and robot states into a reference
body velocity (``feedback``), the Raibert heuristic turns it into foot targets
(``raibert``), and the reward is shaped by how well body and feet follow them
(``shaping``). None of it is an observation; the deployed policy never sees it.
"""
