"""Operator commands on the running guidance, each answered at once.

The desk works on the station between two guidance steps (under the service's step
lock): a command is checked against the fleet as it is now, applied or refused with
the reason, and written to the audit log with its answer. Nothing here reads a socket
or the clock; time is the station's service time.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from typing import Any

from bridge.guidance.fleet import Phase, VehiclePlan
from bridge.serve.audit import AuditLog
from bridge.station import Station


class UnknownVehicle(LookupError):
    """No vehicle with that id in the service's configuration."""

    def __init__(self, vehicle: int, known: list[int]) -> None:
        super().__init__(
            f"no vehicle {vehicle} in this service; its vehicles are "
            + ", ".join(str(k) for k in known)
        )
        self.vehicle = vehicle


@dataclass(frozen=True)
class Answer:
    """A command's answer: accepted, or not and why; what happens next."""

    command: str
    accepted: bool
    reason: str
    vehicle: int | None = None
    t_s: float = 0.0
    detail: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "command": self.command,
            "accepted": self.accepted,
            "reason": self.reason,
            "t_s": round(self.t_s, 3),
        }
        if self.vehicle is not None:
            out["vehicle"] = self.vehicle
        out.update(self.detail)
        return out


class OperatorDesk:
    """Reinsert, cancel, hold and resume, on the station's guidance."""

    def __init__(
        self,
        station: Station,
        audit: AuditLog,
        lock: contextlib.AbstractContextManager[Any] | None = None,
    ) -> None:
        self.station = station
        self.audit = audit
        self.lock: contextlib.AbstractContextManager[Any] = lock or contextlib.nullcontext()

    # -- commands ------------------------------------------------------------------------
    def reinsert(
        self, vehicle: int, *, after_s: float | None = None, not_before_s: float | None = None
    ) -> Answer:
        """Reinsert a loiter vehicle at its slot's first pass of D at or after now +
        ``after_s`` (or the service time ``not_before_s``; neither: the next pass)."""
        with self.lock:
            plan = self._plan(vehicle)
            t = self.station.t
            args = {"after_s": after_s, "not_before_s": not_before_s}
            refused = self._cannot_leave(plan)
            if refused is None and after_s is not None and not_before_s is not None:
                refused = "give after_s or not_before_s, not both"
            if refused is not None:
                return self._answer("reinsert", False, refused, vehicle, args)
            at = max(not_before_s, t) if not_before_s is not None else t + (after_s or 0.0)
            replaced = plan.request_t_s is not None or plan.request_after_s is not None
            detail: dict[str, Any] = {**args, "request_t_s": round(at, 3)}
            if plan.phase is Phase.JOIN:
                # Counted from the end of its join, as a scripted request is.
                plan.request_after_s = at - t
                reason = (
                    "accepted: it is still joining its slot; the decision is taken at the "
                    "slot's first pass of D once it has joined"
                )
            else:
                plan.request_t_s = at
                plan.last_pass_decided_t_s = None
                assert plan.slot is not None
                t_pass = self.station.guidance.slots.next_pass_of_d(plan.slot, at)
                detail["next_pass_t_s"] = round(t_pass, 2)
                reason = f"accepted: decided when slot {plan.slot} passes D at t = {t_pass:.1f} s"
            if self.station.guidance.held:
                reason += " (the service is held: no decision until resume)"
            if replaced:
                reason += "; replaces the pending request"
            return self._answer("reinsert", True, reason, vehicle, detail)

    def divert(self, vehicle: int) -> Answer:
        """Divert a main-lane vehicle into a free loiter slot, planned now: accepted
        with its slot and times, or the reason it flies on along the main lane."""
        with self.lock:
            plan = self._plan(vehicle)
            st = self.station
            if plan.lane != "main" or plan.phase is not Phase.MAIN:
                where = (
                    "is diverted already"
                    if plan.phase is Phase.INCOMING
                    else (
                        f"is a loiter vehicle (phase {plan.phase.value})"
                        if plan.lane == "loiter"
                        else f"is not on the main lane yet (phase {plan.phase.value})"
                    )
                )
                return self._answer(
                    "divert",
                    False,
                    f"vehicle {vehicle} {where}: only a main-lane UAV can be diverted",
                    vehicle,
                )
            if st.guidance.held:
                return self._answer(
                    "divert", False, "the service is held: no new decisions until resume", vehicle
                )
            d = st.guidance.divert(vehicle, st.t, st.fleet)
            detail = {k: v for k, v in d.to_json().items() if k not in ("vehicle", "t_s")}
            detail.pop("accepted")
            reason = detail.pop("reason")
            return self._answer(
                "divert", d.accepted, ("accepted: " if d.accepted else "") + reason, vehicle, detail
            )

    def cancel(self, vehicle: int) -> Answer:
        """Cancel a vehicle's pending reinsertion request (not a committed plan)."""
        with self.lock:
            plan = self._plan(vehicle)
            if plan.phase is Phase.OUTGOING:
                return self._answer(
                    "cancel",
                    False,
                    f"vehicle {vehicle} has left the loiter on its plan: a committed plan is "
                    f"flown to its merge, not cancelled",
                    vehicle,
                )
            if plan.request_t_s is None and plan.request_after_s is None:
                return self._answer(
                    "cancel", False, f"vehicle {vehicle} has no pending request", vehicle
                )
            plan.request_t_s = None
            plan.request_after_s = None
            return self._answer("cancel", True, "accepted: the request is withdrawn", vehicle)

    def hold(self) -> Answer:
        """No new reinsertion decisions; committed plans fly on; requests wait."""
        with self.lock:
            guidance = self.station.guidance
            if guidance.held:
                return self._answer("hold", False, "already held")
            guidance.held = True
            pending = self._pending()
            return self._answer(
                "hold",
                True,
                "accepted: no new decisions until resume; plans already flying continue",
                detail={"pending_requests": pending},
            )

    def resume(self) -> Answer:
        with self.lock:
            guidance = self.station.guidance
            if not guidance.held:
                return self._answer("resume", False, "not held")
            guidance.held = False
            return self._answer(
                "resume",
                True,
                "accepted: pending requests are decided at their slots' next passes of D",
                detail={"pending_requests": self._pending()},
            )

    # -- helpers -------------------------------------------------------------------------
    def _plan(self, vehicle: int) -> VehiclePlan:
        plans = self.station.guidance.plans
        if vehicle not in plans:
            raise UnknownVehicle(vehicle, sorted(plans))
        return plans[vehicle]

    def _cannot_leave(self, plan: VehiclePlan) -> str | None:
        """Why the vehicle cannot be asked to leave the loiter, or None."""
        sid = plan.sysid
        if plan.lane != "loiter":
            return (
                f"vehicle {sid} belongs to the main lane: only a loiter vehicle can be reinserted"
            )
        if plan.phase is Phase.OUTGOING:
            return f"vehicle {sid} has already left the loiter and is on its way to merge"
        if plan.phase is Phase.MAIN:
            return f"vehicle {sid} has already been reinserted and flies the main lane"
        link = self.station.links[sid]
        if link.lost:
            return (
                f"no telemetry from vehicle {sid} since t = {link.lost_t_s:.1f} s (link lost): "
                f"a plan for it could not be verified"
            )
        if link.fix is None:
            return f"vehicle {sid} has not been heard from yet"
        return None

    def _pending(self) -> list[int]:
        return sorted(
            sid
            for sid, p in self.station.guidance.plans.items()
            if p.request_t_s is not None
            or (p.phase is Phase.JOIN and p.request_after_s is not None)
        )

    def _answer(
        self,
        command: str,
        accepted: bool,
        reason: str,
        vehicle: int | None = None,
        detail: dict[str, Any] | None = None,
    ) -> Answer:
        answer = Answer(command, accepted, reason, vehicle, self.station.t, dict(detail or {}))
        self.audit.write("command", answer.to_json())
        return answer
