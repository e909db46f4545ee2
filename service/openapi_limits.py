"""This service's work limits (service.settings) written into its OpenAPI document.

The request bodies' schemas are the pydantic models' own (the Observation is the simulator's);
the limits a deployment sets are added on top as ``maximum`` / ``maxItems`` and a description of
the combined ones (layout cells, tsp), the planner names served, and the session links let a client (or schemathesis'
stateful tests) follow an opened session to its steps and its close with the owner secret.
"""

from __future__ import annotations

SESSION_PARAMETERS = {"session_id": "$response.body#/session", "header.X-Session-Secret": "$response.body#/secret"}


def _set(props: dict, name: str, key: str, value) -> None:
    if name in props:
        props[name][key] = value


def _limits_text(s) -> str:
    return (f"Limits of this service: grid_size <= {s.max_grid_size}, at most {s.max_relays} relays and "
            f"{s.max_safe_spots} safe spots, range_cells <= {s.max_range_cells:g}, relays x cells in range "
            f"<= {s.max_layout_cells} (summed over the distinct layouts of a request), at most "
            f"{s.max_request_points} relays plus safe spots per request, for tsp at most {s.max_tsp_relays} relays and "
            f"{s.max_tsp_tours} distinct relay sets per request, for learned planners and lookahead-macro grid_size^2 x (relays + 1) <= "
            f"{s.max_learned_table_cells}; batches of at most {s.max_batch} observations ({s.costly_max_batch} "
            f"for planners that decide at lookahead's cost, {s.costly_max_points} relays plus safe spots per "
            f"request for them; GET /v1/planners gives each planner's max_batch and max_points), at most "
            f"{s.max_end_game_observations} observations per request in an end game (dqn-target's, lookahead-end-game's: "
            f"the last 100 slots, "
            f"with recharge_power_w and energy_used_j given)"
            + "".join(f", {n} for {p}" for p, n in sorted(s.planner_max_batch.items()))
            + "".join(f"; relays plus safe spots per request at most {n} for {p}"
                      for p, n in sorted(s.planner_max_points.items()))
            + "; every number finite. Over a limit: 422.")


def document_limits(schema: dict, s, planners: list[str] | None = None) -> dict:
    """``planners``: the names this worker serves (ready ones), listed as the ``planner`` enum."""
    for item in schema.get("paths", {}).values():
        item.pop("head", None)  # HEAD answers as GET without a body; one operation is documented
    defs = schema.get("components", {}).get("schemas", {})
    if planners:
        for name in ("NextMoveRequest", "NextMovesRequest", "SessionRequest"):
            prop = defs.get(name, {}).get("properties", {}).get("planner")
            if prop is not None:
                prop["enum"] = list(planners)
                prop["description"] = "one of the planners this worker serves (GET /v1/planners)"
    obs = defs.get("Observation")
    if obs is not None:
        props = obs.get("properties", {})
        _set(props, "grid_size", "maximum", s.max_grid_size)
        _set(props, "range_cells", "maximum", s.max_range_cells)
        _set(props, "safe_spots", "maxItems", s.max_safe_spots)
        obs["description"] = (obs.get("description", "") + "\n\n" + _limits_text(s)).strip()
    relays = defs.get("RelayTable")
    if relays is not None:
        for prop in relays.get("properties", {}).values():
            if prop.get("type") == "array":
                prop["maxItems"] = s.max_relays
    batch = defs.get("NextMovesRequest")
    if batch is not None:
        _set(batch.get("properties", {}), "observations", "maxItems", s.max_batch)
    opened = schema.get("paths", {}).get("/v1/sessions", {}).get("post", {}).get("responses", {}).get("201")
    if opened is not None:
        opened["links"] = {
            "StepSession": {"operationId": "session_next_move", "parameters": dict(SESSION_PARAMETERS)},
            "CloseSession": {"operationId": "close_session", "parameters": dict(SESSION_PARAMETERS)},
        }
    return schema
