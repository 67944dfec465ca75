"""A hand-written CommonRoad 2020a scenario with known answers, for the reader tests.

Seven lanelets along x in [0, 20] (and one beyond): 1 eastbound with the westbound 3 on its
left (opposite direction: not a neighbour) and the bus lane 4 on its right, the bicycle lane
5, the sidewalk 6 and the crosswalk 7 (neither is a lane); 2 follows 1 inside an
intersection. Obstacles: a cyclist (speed along the heading), a pedestrian (point-mass
velocity components), a car with positions only (finite differences), a parked car, a road
boundary (skipped), and a planning problem (no track).
"""


def _bound(tag: str, pts: list[tuple[float, float]]) -> str:
    inner = "".join(f"<point><x>{x}</x><y>{y}</y></point>" for x, y in pts)
    return f"<{tag}>{inner}</{tag}>"


def _lanelet(lid: int, left, right, extra: str) -> str:
    bounds = _bound("leftBound", left) + _bound("rightBound", right)
    return f'<lanelet id="{lid}">{bounds}{extra}</lanelet>'


def _state(t: int, x: float, y: float, fields: str) -> str:
    return (
        f"<position><point><x>{x}</x><y>{y}</y></point></position>"
        f"<time><exact>{t}</exact></time>{fields}"
    )


def _initial(x, y, yaw, v):
    return (
        f"<initialState><position><point><x>{x}</x><y>{y}</y></point></position>"
        f"<orientation><exact>{yaw}</exact></orientation><time><exact>0</exact></time>"
        f"<velocity><exact>{v}</exact></velocity><acceleration><exact>0</exact></acceleration>"
        "<yawRate><exact>0</exact></yawRate><slipAngle><exact>0</exact></slipAngle></initialState>"
    )


def _rect(length, width):
    return f"<shape><rectangle><length>{length}</length><width>{width}</width></rectangle></shape>"


def scenario_2020a() -> str:
    lanelets = [
        # 1: eastbound, y 0..3.5; opposite lane 3 on its left, bus lane 4 on its right.
        _lanelet(
            1,
            [(0, 3.5), (20, 3.5)],
            [(0, 0), (20, 0)],
            '<successor ref="2"/><adjacentLeft ref="3" drivingDir="opposite"/>'
            '<adjacentRight ref="4" drivingDir="same"/><laneletType>urban</laneletType>'
            '<trafficSignRef ref="100"/>',
        ),
        # 2: eastbound inside the intersection.
        _lanelet(
            2,
            [(20, 3.5), (40, 3.5)],
            [(20, 0), (40, 0)],
            '<predecessor ref="1"/><laneletType>urban</laneletType>',
        ),
        # 3: westbound, y 3.5..7.
        _lanelet(
            3,
            [(20, 3.5), (0, 3.5)],
            [(20, 7), (0, 7)],
            '<adjacentLeft ref="1" drivingDir="opposite"/><laneletType>urban</laneletType>',
        ),
        # 4: eastbound bus lane, y -3.5..0.
        _lanelet(
            4,
            [(0, 0), (20, 0)],
            [(0, -3.5), (20, -3.5)],
            '<adjacentLeft ref="1" drivingDir="same"/><adjacentRight ref="5" drivingDir="same"/>'
            "<laneletType>busLane</laneletType>",
        ),
        # 5: eastbound bicycle lane, y -5..-3.5, with a sidewalk on its right.
        _lanelet(
            5,
            [(0, -3.5), (20, -3.5)],
            [(0, -5), (20, -5)],
            '<adjacentLeft ref="4" drivingDir="same"/><adjacentRight ref="6" drivingDir="same"/>'
            "<laneletType>bicycleLane</laneletType>",
        ),
        # 6: sidewalk, y -7..-5 (not a lane).
        _lanelet(
            6,
            [(0, -5), (20, -5)],
            [(0, -7), (20, -7)],
            '<adjacentLeft ref="5" drivingDir="same"/><laneletType>sidewalk</laneletType>',
        ),
        # 7: crosswalk across everything at x 10..13 (not a lane; a crosswalk).
        _lanelet(
            7, [(10, -7), (10, 7)], [(13, -7), (13, 7)], "<laneletType>crosswalk</laneletType>"
        ),
    ]
    sign = (
        '<trafficSign id="100"><trafficSignElement><trafficSignID>274</trafficSignID>'
        "<additionalValue>13.89</additionalValue></trafficSignElement>"
        "<position><point><x>0</x><y>0</y></point></position><virtual>false</virtual></trafficSign>"
    )
    intersection = (
        '<intersection id="200"><incoming id="201"><incomingLanelet ref="1"/>'
        '<successorsStraight ref="2"/></incoming>'
        '<crossing><crossingLanelet ref="7"/></crossing></intersection>'
    )
    bike_fields = (
        "<orientation><exact>0</exact></orientation><velocity><exact>4</exact></velocity>"
        "<acceleration><exact>0</exact></acceleration>"
    )
    walker_fields = "<velocity><exact>0</exact></velocity><velocityY><exact>1.2</exact></velocityY>"
    bike = "".join(
        f"<state>{_state(t, 1 + 0.4 * t, -4.25, bike_fields)}</state>" for t in range(1, 11)
    )
    walker = "".join(
        f"<state>{_state(t, 11.5, -6 + 0.12 * t, walker_fields)}</state>" for t in range(1, 11)
    )
    car = "".join(f"<state>{_state(t, 2 + 1.0 * t, 1.75, '')}</state>" for t in range(1, 11))
    obstacles = (
        f'<dynamicObstacle id="300"><type>bicycle</type>{_rect(1.8, 0.6)}'
        f"{_initial(1, -4.25, 0, 4)}<trajectory>{bike}</trajectory></dynamicObstacle>"
        f'<dynamicObstacle id="301"><type>pedestrian</type>{_rect(0.5, 0.5)}'
        f"{_initial(11.5, -6, 1.5707963, 1.2)}<trajectory>{walker}</trajectory></dynamicObstacle>"
        f'<dynamicObstacle id="302"><type>car</type>{_rect(4.5, 1.8)}'
        f"{_initial(2, 1.75, 0, 10)}<trajectory>{car}</trajectory></dynamicObstacle>"
        f'<staticObstacle id="400"><type>parkedVehicle</type>{_rect(4.4, 1.8)}'
        f"{_initial(30, -1.75, 3.1415927, 0)}</staticObstacle>"
        f'<staticObstacle id="401"><type>roadBoundary</type>{_rect(40, 0.2)}'
        f"{_initial(20, 7.1, 0, 0)}</staticObstacle>"
    )
    problem = (
        f'<planningProblem id="500">{_initial(5, 1.75, 0, 8)}'
        "<goalState><time><intervalStart>0</intervalStart><intervalEnd>10</intervalEnd></time>"
        "</goalState></planningProblem>"
    )
    return (
        "<?xml version='1.0' encoding='UTF-8'?>\n"
        '<commonRoad timeStepSize="0.1" commonRoadVersion="2020a" author="lonplan tests" '
        'affiliation="lonplan" source="hand-written" benchmarkID="ZAM_Lonplan-1_1_T-1" '
        'date="2026-01-01"><location><geoNameId>-999</geoNameId><gpsLatitude>999</gpsLatitude>'
        "<gpsLongitude>999</gpsLongitude></location><scenarioTags><urban/></scenarioTags>"
        + "".join(lanelets)
        + sign
        + intersection
        + obstacles
        + problem
        + "</commonRoad>\n"
    )
