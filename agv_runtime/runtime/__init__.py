"""The asyncio shell: composes drivers, the planner core, recorder and telemetry."""
