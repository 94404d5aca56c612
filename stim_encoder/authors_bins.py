"""The authors' observation bins (main/pong_trials/pong_statetoobs.py @ e276551) as an encoder option.

Switch `bins`: rig (stim_encoder.encoding: 38 equal ball-x bins, 8 equal y bins of 75 px) | authors:
  * every coordinate is first truncated to an int (int(), towards zero; the paddle's is int of its centre);
  * ball x: bin 0 is [0, 16); then [15 + 16 (k - 1), 15 + 16 k) for k = 1..37, whose first pixel already
    belongs to the bin before (the ranges overlap by one px and the first match wins); x > 600 -> 37, x < 0 -> 0;
  * ball y and paddle centre: bins of 86 px from 0, [0, 86) .. [516, 602) -> 0..6; y > 600 -> 7 (the test
    for > 600 comes before the last range's), y < 0 -> 0. So bin 7 is only reached by a ball past the wall,
    and the paddle centre (125..475 px) only reaches bins 1..5.
Only the sensory frame changes: the electrode of the y bin and the rate of the x bin, as the rig encodes them.
"""
from __future__ import annotations

from stim_encoder.encoding import StimEncoder

BALL_X_BIN_PX = 16
Y_BIN_PX = 86
FIELD_PX = 600


def authors_ball_x_bin(x: float) -> int:
    bx = int(x)
    if 0 <= bx < BALL_X_BIN_PX:
        return 0
    if bx > FIELD_PX:
        return 37
    if bx < 0:
        return 0
    # ranges [15 + 16 (k - 1), 15 + 16 k) for k >= 1; the overlapping first pixel went to the bin before
    return min((bx - 15) // BALL_X_BIN_PX + 1, 37)


def authors_y_bin(y: float) -> int:
    by = int(y)
    if 0 <= by < Y_BIN_PX:
        return 0
    if by > FIELD_PX:
        return 7
    if by < 0:
        return 0
    return by // Y_BIN_PX


class AuthorsBinsEncoder(StimEncoder):
    """StimEncoder whose sensory frames use the authors' bins."""

    def sensory_frame(self, state):
        return self._sensory(state.tick, authors_ball_x_bin(state.ball_x), authors_y_bin(state.ball_y),
                             authors_y_bin(state.paddle_y))  # int() of the centre, as pong_statetoobs.py:48
