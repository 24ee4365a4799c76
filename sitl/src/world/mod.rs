//! The search world (being written): area, obstacles, buildings, victims, detection, collisions,
//! shadow zones, and the kinematic motion model.
