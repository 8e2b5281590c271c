; Pierside AUV domain (PDDL 2.1, durative actions, numeric fluents).
; After Chrpa et al., "On Mixed-Initiative Planning and Control for AUVs" (IROS 2015), Sec. IV,
; with the Pierside contract's rules: energy checked and spent at the start of an action, at most
; one vehicle per location, at most one vehicle surveying an area, data delivered only at the
; sampling vehicle's own depot, one action at a time per vehicle; minimise total time.
;
; One action at a time: every action needs (at ?v ?l) at its start and deletes it there, so while
; a vehicle acts it is "at" nowhere and no other action of it can start. Sample and communicate
; give the place back at their end; move and survey arrive somewhere else. (An explicit `idle`
; lock says the same but makes LPG-TD's search several times slower.) The vehicle's place stays
; not `free` while it samples or communicates, so no other vehicle can arrive there meanwhile.
;
; Units: metres, seconds, watt-hours. Energy rates are precomputed per vehicle and payload so
; every expression is linear in the planner's eyes:
;   move-wh-per-m  = move_w / (speed * 3600)   (propulsion energy per metre travelled)
;   payload-wh-per-s = power_w / 3600          (payload energy per second switched on)
(define (domain pierside-auv)
  (:requirements :typing :durative-actions :fluents :equality :negative-preconditions)
  (:types vehicle payload phenomenon task location)

  (:predicates
    (at ?v - vehicle ?l - location)            ; the vehicle is at the location
    (base ?v - vehicle ?l - location)          ; the vehicle's depot
    (has ?v - vehicle ?p - payload)            ; the vehicle carries the payload
    (at-phen ?x - phenomenon ?l - location)    ; a location of the phenomenon (survey: entry and exit)
    (task-desc ?t - task ?x - phenomenon ?p - payload) ; the task: observe x with p
    (sample-task ?t - task)                    ; done by holding station (sample)
    (survey-task ?t - task)                    ; done by covering an area (survey)
    (sampled ?t - task ?v - vehicle)           ; v holds the task's data
    (data ?t - task)                           ; the task's data has been delivered
    (free ?l - location)                       ; no vehicle is at the location
    (area-free ?x - phenomenon)                ; no vehicle surveys the area now
  )

  (:functions
    (dist ?a ?b - location)                    ; geodesic distance, m
    (speed ?v - vehicle)                       ; m/s
    (battery-level ?v - vehicle)               ; Wh left
    (move-wh-per-m ?v - vehicle)               ; propulsion energy per metre, Wh/m
    (payload-wh-per-s ?p - payload)            ; payload energy per second, Wh/s
    (survey-length ?t - task)                  ; length of the coverage path, m
    (sample-duration ?t - task)                ; s
    (communicate-duration)                     ; s
  )

  (:durative-action move
    :parameters (?v - vehicle ?from ?to - location)
    :duration (= ?duration (/ (dist ?from ?to) (speed ?v)))
    :condition (and
      (at start (not (= ?from ?to)))
      (at start (at ?v ?from))
      (at start (>= (battery-level ?v) (* (dist ?from ?to) (move-wh-per-m ?v))))
      (at end (free ?to)))
    :effect (and
      (at start (not (at ?v ?from)))
      (at start (free ?from))
      (at start (decrease (battery-level ?v) (* (dist ?from ?to) (move-wh-per-m ?v))))
      (at end (not (free ?to)))
      (at end (at ?v ?to))))

  (:durative-action sample
    :parameters (?v - vehicle ?t - task ?x - phenomenon ?p - payload ?l - location)
    :duration (= ?duration (sample-duration ?t))
    :condition (and
      (at start (sample-task ?t))
      (at start (task-desc ?t ?x ?p))
      (at start (has ?v ?p))
      (at start (at-phen ?x ?l))
      (at start (>= (battery-level ?v) (* (sample-duration ?t) (payload-wh-per-s ?p))))
      (at start (at ?v ?l)))
    :effect (and
      (at start (not (at ?v ?l)))
      (at start (decrease (battery-level ?v) (* (sample-duration ?t) (payload-wh-per-s ?p))))
      (at end (at ?v ?l))
      (at end (sampled ?t ?v))))

  (:durative-action survey
    :parameters (?v - vehicle ?t - task ?x - phenomenon ?p - payload ?from ?to - location)
    :duration (= ?duration (/ (survey-length ?t) (speed ?v)))
    :condition (and
      (at start (not (= ?from ?to)))
      (at start (survey-task ?t))
      (at start (task-desc ?t ?x ?p))
      (at start (has ?v ?p))
      (at start (at-phen ?x ?from))
      (at start (at-phen ?x ?to))
      (at start (area-free ?x))
      (at start (at ?v ?from))
      (at start (>= (battery-level ?v)
                    (+ (* (survey-length ?t) (move-wh-per-m ?v))
                       (* (/ (survey-length ?t) (speed ?v)) (payload-wh-per-s ?p)))))
      (at end (free ?to)))
    :effect (and
      (at start (not (area-free ?x)))
      (at start (not (at ?v ?from)))
      (at start (free ?from))
      (at start (decrease (battery-level ?v)
                          (+ (* (survey-length ?t) (move-wh-per-m ?v))
                             (* (/ (survey-length ?t) (speed ?v)) (payload-wh-per-s ?p)))))
      (at end (area-free ?x))
      (at end (not (free ?to)))
      (at end (at ?v ?to))
      (at end (sampled ?t ?v))))

  ; the paper's collect-data
  (:durative-action communicate
    :parameters (?v - vehicle ?t - task ?l - location)
    :duration (= ?duration (communicate-duration))
    :condition (and
      (at start (sampled ?t ?v))
      (at start (base ?v ?l))
      (at start (at ?v ?l)))
    :effect (and
      (at start (not (at ?v ?l)))
      (at end (at ?v ?l))
      (at end (data ?t))))
)
