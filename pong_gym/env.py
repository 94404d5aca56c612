"""The DishBrain Pong rig as a Gymnasium environment, built from the same cores as the rig.

`DishBrainPongEnv` plays one rig session per Gymnasium episode: the engine (pong_game_node.game), the
stimulation encoder (stim_encoder.encoding) and the decoder (agent_node.decoding), built by
rig_interfaces.config from a SessionConfig exactly as `rig run --in-process` builds them (rig.loop.run_session),
so `reset(seed=s)` plays the session `rig run --in-process --seed s` plays, given the same actions.
docs/gym.md is the user's guide.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Dict, List, Optional, Tuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from agent_node.decoding import decode
from pong_game_node.game import (
    DEFAULT_TICK_S, FIELD_HEIGHT, FIELD_WIDTH, PADDLE_FRICTION, PADDLE_HEIGHT, PADDLE_MAX_Y, PADDLE_MIN_Y,
    PADDLE_THRUST, PADDLE_WIDTH, SERVE_VX, SERVE_VY_OFFSET, SERVE_VY_SCALE, Action, Episode, Event, GameState,
    Phase,
)
from rig_interfaces.config import SessionConfig, build_encoder, build_game
from stim_encoder.encoding import (
    ELECTRODES, N_BALL_X_BINS, N_BALL_Y_BINS, N_PADDLE_Y_BINS, RIG_MAXIMA, Condition, Frame, FrameKind,
    SafetyEnvelope, StimulusCode,
)

OBSERVATIONS = ("decoded", "state", "frame")
STATE_FIELDS = ("ball_x", "ball_y", "ball_vx", "ball_vy", "paddle_y", "paddle_v")
REWARD = {Event.HIT: 1.0, Event.MISS: -1.0}  # every other event: 0
RENDER_SCALE = 0.5  # rendered pixels per field px: a 300 x 300 image


class DishBrainPongEnv(gym.Env):
    """The rig's Pong, one session per episode, seen through the rig's stimulation.

    ## Action space

    `Discrete(3)`, the engine's `Action` values (paddle thrust per engine step, "up" is +y):

    | value | action | thrust (px / step^2) |
    |-------|--------|----------------------|
    | 0     | UP     | +10                  |
    | 1     | DOWN   | -10                  |
    | 2     | STAY   | 0                    |

    ## Observation space

    `observation="decoded"` (default): what the agent node sees, the encoder's sensory frame decoded by
    `agent_node.decoding.decode`, `MultiDiscrete([38, 8, 8])`:

    | index | field        | values | meaning                                              |
    |-------|--------------|--------|------------------------------------------------------|
    | 0     | ball_x_bin   | 0..37  | ball distance from the paddle, 0 nearest (rate code) |
    | 1     | ball_y_bin   | 0..7   | ball height, 0 at the bottom (place code)            |
    | 2     | paddle_y_bin | 0..7   | paddle centre height, 0 at the bottom (place code)   |

    A frame without sensory input (condition "rest", or a sensory frame refused by a lowered safety envelope)
    decodes to nothing: the observation is then (0, 0, 0) and `info["observed"]` is False.

    `observation="state"`: the raw game state, `Box(6,)` of float64 (the engine's own numbers):

    | index | field    | unit    | range       | note                                           |
    |-------|----------|---------|-------------|------------------------------------------------|
    | 0     | ball_x   | px      | -12 .. 600  | 0 = the paddle's face; below 0 only on a miss  |
    | 1     | ball_y   | px      | 0 .. 600    | 0 = the bottom of the field                    |
    | 2     | ball_vx  | px/step | -12 .. 12   | the ball's speed never changes, only its sign  |
    | 3     | ball_vy  | px/step | -16 .. 16   | drawn at each serve (-2 .. 12), then bounces   |
    | 4     | paddle_y | px      | 125 .. 475  | the paddle's centre (the paddle is 250 px tall)|
    | 5     | paddle_v | px/step | -100 .. 100 | terminal speed = thrust / friction             |

    The counters (tick, rally, hits) are in `info`.

    `observation="frame"`: the stimulation of the frame the agent answers, `Box(16, 3)` of float32, one row
    per electrode (s0..s7 sensory, p0..p7 proprioceptive) with columns (rate Hz, amplitude mV, pulse width
    us), between 0 and the rig's maxima (100 Hz, 150 mV, 200 us).

    ## Rewards

    +1 on a hit, -1 on a miss, 0 otherwise. A culture on the rig gets no reward: it only receives feedback
    stimulation (predictable after a hit, unpredictable after a miss), and the agents of this project learn
    only from those feedback frames (`info["frames"]`), never from this number. It is here for RL agents.

    ## Steps

    One step = one RALLY tick: the action moves the paddle for one engine step. A step that ends the rally
    (a miss) also plays the WAIT ticks that follow it (the paddle is frozen there and nothing is asked), up
    to and including the next serve, so every step asks for an action exactly where the rig's agent is asked.
    `info["frames"]` holds every frame delivered during the step, in delivery order (after a miss: the miss
    feedback, then the serve's sensory frame); the observation is decoded from the last of them.

    ## Episode end

    `terminated`: the session length is over (`episodes` rallies, 70 by default, or `minutes` of simulated
    time). `truncated`: the `cap_minutes` safety stop (120 simulated minutes), which ends sessions that a
    parked paddle would otherwise play forever; the open rally is then not in the episode table. The final
    observation of a session that ends on a miss is the frame the encoder would send for the final state (not
    delivered, not in `info["frames"]`).

    ## Seeding

    `reset(seed=s)` plays the session of seed s: the game's serves and the encoder's miss electrodes come from
    `rig_interfaces.seeding.session_streams(s)`, as in `rig run --in-process --seed s`. `reset()` without a
    seed draws the session seed from the env's own generator (`np_random`) and reports it in `info["seed"]`.

    ## Arguments

    `condition` (stimulus | silent | no-feedback | rest), `episodes`, `minutes`, `cap_minutes`, `tick_s`,
    `stimulation` (a StimulusCode) and `envelope` (a SafetyEnvelope) are the SessionConfig's; `observation`
    is one of "decoded", "state", "frame"; `render_mode` is None or "rgb_array".

    ## Info

    `tick`, `rally`, `rally_hits`, `total_hits` (of the state the step ends in), `event` (the `Event` of the
    tick the action played), `frames` (the frames delivered), `observed` (the frame carried sensory input);
    after reset also `seed`. `episodes` (the episode table so far) and `config` are attributes.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1 / DEFAULT_TICK_S))}

    def __init__(self, condition: Condition | str = Condition.STIMULUS, episodes: Optional[int] = 70,
                 minutes: Optional[float] = None, cap_minutes: float = 120.0, tick_s: float = DEFAULT_TICK_S,
                 stimulation: Optional[StimulusCode] = None, envelope: Optional[SafetyEnvelope] = None,
                 observation: str = "decoded", render_mode: Optional[str] = None) -> None:
        if observation not in OBSERVATIONS:
            raise ValueError(f"unknown observation {observation!r}; choose one of {', '.join(OBSERVATIONS)}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; choose None or 'rgb_array'")
        # The seed is a placeholder until reset(seed=...); the SessionConfig validates everything else now.
        self.config = SessionConfig(seed=0, condition=condition, episodes=episodes, minutes=minutes,
                                    cap_minutes=cap_minutes, tick_s=tick_s,
                                    stimulation=stimulation or StimulusCode(), envelope=envelope or SafetyEnvelope())
        self.observation = observation
        self.render_mode = render_mode
        self.action_space = spaces.Discrete(len(Action))
        self.observation_space = self._observation_space(observation)
        self._game = None
        self._encoder = None
        self._state: Optional[GameState] = None
        self._over = False

    @staticmethod
    def _observation_space(observation: str) -> spaces.Space:
        if observation == "decoded":
            return spaces.MultiDiscrete([N_BALL_X_BINS, N_BALL_Y_BINS, N_PADDLE_Y_BINS])
        if observation == "state":
            vy = SERVE_VY_SCALE + abs(SERVE_VY_OFFSET)  # |vy| of any serve, bounces only flip its sign
            speed = PADDLE_THRUST / PADDLE_FRICTION
            low = np.array([-SERVE_VX, 0.0, -SERVE_VX, -vy, PADDLE_MIN_Y, -speed])
            high = np.array([FIELD_WIDTH, FIELD_HEIGHT, SERVE_VX, vy, PADDLE_MAX_Y, speed])
            return spaces.Box(low, high, dtype=np.float64)
        # Delivered frames are inside the session's envelope, which can never exceed the rig's maxima.
        top = np.array([RIG_MAXIMA.max_rate_hz, RIG_MAXIMA.max_amplitude_mv, RIG_MAXIMA.max_pulse_width_us])
        return spaces.Box(np.zeros((len(ELECTRODES), 3), np.float32),
                          np.tile(top, (len(ELECTRODES), 1)).astype(np.float32), dtype=np.float32)

    # ------------------------------------------------------------------ the Gymnasium API
    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None) -> Tuple[np.ndarray, dict]:
        """Start a new session (options: unused)."""
        super().reset(seed=seed)
        session_seed = int(seed) if seed is not None else int(self.np_random.integers(2**31))
        self.config = dataclasses.replace(self.config, seed=session_seed)
        self._game, self._encoder = build_game(self.config), build_encoder(self.config)
        self._state = self._game.state
        self._over = False
        frames = self._encoder.encode(self._state)
        observation, observed = self._observe(self._state, frames)
        return observation, dict(self._info(self._state.event, frames, observed), seed=session_seed)

    def step(self, action) -> Tuple[np.ndarray, float, bool, bool, dict]:
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        if self._over:
            raise RuntimeError("the session is over: call reset() to start a new one")
        if not self.action_space.contains(action):
            raise ValueError(f"action {action!r} is not in {self.action_space}")
        length = self.config.length
        # The order of rig.loop.run_session: step the game, encode the new state, then ask whether the session
        # is over; the frames of the last tick are delivered before the session ends.
        state = self._game.step(Action(int(action)))
        event = state.event
        frames = self._encoder.encode(state)
        self._over = length.over(self._game)
        while state.phase == Phase.WAIT and not self._over:
            state = self._game.step(Action.STAY)  # ignored: the paddle is frozen while the game waits
            frames += self._encoder.encode(state)
            self._over = length.over(self._game)
        self._state = state
        truncated = self._over and length.capped(self._game)
        terminated = self._over and not truncated
        observation, observed = self._observe(state, frames)
        return observation, REWARD.get(event, 0.0), terminated, truncated, self._info(event, frames, observed)

    def render(self) -> Optional[np.ndarray]:
        """An RGB image of the field (rgb_array mode): the paddle on the left, the ball, y up."""
        if self.render_mode is None:
            gym.logger.warn("render() without a render_mode: make the env with render_mode='rgb_array'")
            return None
        size = int(FIELD_WIDTH * RENDER_SCALE)
        image = np.zeros((size, size, 3), np.uint8)
        if self._state is None:
            return image
        s = self._state

        def row(y: float) -> int:  # field y (up) -> image row (down)
            return int(np.clip(size - 1 - y * RENDER_SCALE, 0, size - 1))

        top, bottom = row(s.paddle_y + PADDLE_HEIGHT / 2), row(s.paddle_y - PADDLE_HEIGHT / 2)
        image[top:bottom + 1, :max(1, int(PADDLE_WIDTH * RENDER_SCALE))] = (255, 255, 255)
        if s.phase == Phase.RALLY:
            r, c = row(s.ball_y), int(np.clip(s.ball_x * RENDER_SCALE, 0, size - 1))
            image[max(r - 3, 0):r + 4, max(c - 3, 0):c + 4] = (255, 200, 0)
        return image

    # ------------------------------------------------------------------ the session
    @property
    def episodes(self) -> List[Episode]:
        """The episode table of the current session so far: one row per finished rally, as run_session's."""
        return list(self._game.episodes) if self._game is not None else []

    @property
    def capped(self) -> bool:
        """The session ended on the cap_minutes safety stop."""
        return self._over and self.config.length.capped(self._game)

    # ------------------------------------------------------------------ helpers
    def _observe(self, state: GameState, frames: List[Frame]) -> Tuple[np.ndarray, bool]:
        """The observation of the frame to answer, and whether that frame carried sensory input."""
        frame = self._frame_to_answer(state, frames)
        observed = frame.kind == FrameKind.SENSORY
        if self.observation == "state":
            return np.array([getattr(state, f) for f in STATE_FIELDS], np.float64), observed
        if self.observation == "frame":
            return np.array([frame.rate_hz, frame.amplitude_mv, frame.pulse_width_us], np.float32).T, observed
        decoded = decode(frame).observation
        return (np.array(decoded, np.int64) if observed else np.zeros(3, np.int64)), observed

    def _frame_to_answer(self, state: GameState, frames: List[Frame]) -> Frame:
        """The frame the agent answers: the last one of a RALLY tick (a sensory or an empty frame). A session
        that ends in WAIT has none; its final observation is the frame the encoder would send for that state."""
        if state.phase == Phase.RALLY:
            return frames[-1]
        if self.config.condition == Condition.REST:
            return Frame.empty(state.tick)
        frame = self._encoder.sensory_frame(state)
        # the encoder's rule for a refused sensory frame, without counting a refusal of a frame never sent
        return frame if self.config.envelope.violation(frame) is None else Frame.empty(state.tick)

    def _info(self, event: Event, frames: List[Frame], observed: bool) -> Dict[str, Any]:
        s = self._state
        return {"tick": s.tick, "rally": s.rally, "rally_hits": s.rally_hits, "total_hits": s.total_hits,
                "event": event, "frames": list(frames), "observed": observed}

    def close(self) -> None:
        """Nothing to release: the env holds no process, window or file."""
