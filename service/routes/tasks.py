"""/v1/tasks: the task table (`models.tasks.TASKS`: key joints, goal joints, when goals apply)
and the progress span of each sampler stage, so that clients draw their forms and progress
bars from what the service does instead of their own copies."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from jobs.records import STAGE_SPAN
from models.settings import get_settings
from models.tasks import TASKS, available_tasks
from service.auth import caller
from service.schemas import TaskCatalog, TaskInfo

router = APIRouter(tags=["jobs"], dependencies=[Depends(caller)])


def catalog() -> TaskCatalog:
    """The table, each task marked available where its trained Stage 1 model is installed."""
    ready = available_tasks(get_settings().checkpoint_dir)
    return TaskCatalog(
        tasks=[
            TaskInfo.model_validate({**t.as_dict(), "available": t.name in ready})
            for t in TASKS.values()
        ],
        stage_spans=dict(STAGE_SPAN),
    )


@router.get(
    "/v1/tasks",
    operation_id="list_tasks",
    response_model=TaskCatalog,
    summary="Tasks, their joints, and the progress stages",
)
async def list_tasks() -> TaskCatalog:
    """Every task a job may name, whether a trained model serves it, the joints its goals
    may use and when they apply, and the span of overall progress each sampler stage covers."""
    return catalog()
