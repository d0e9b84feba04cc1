<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="SingleTrack" instantiationToken="{5d0f3c1e-7b2a-4c8e-9a61-3f2b8e4d1c70}"
  description="Nonlinear single-track (bicycle) vehicle with Fiala brush tires, static axle loads, optional first-order rate-limited steering actuator and per-axle tire-parameter scales; ISO 8855 axes, SI units; fixed-step RK4 (h_int) inside each communication step. Plant of the GCMPC steer-by-wire driver assistance (Massera, Terra, Wolf)."
  generationTool="gcmpc-fmu fmu_build" author="gcmpc-fmu" version="0.1.0" license="BSD-3-Clause"
  variableNamingConvention="flat">
  <CoSimulation modelIdentifier="SingleTrack" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUState="true" canSerializeFMUState="true" canReturnEarlyAfterIntermediateUpdate="false"
    hasEventMode="false" providesIntermediateUpdate="false" maxOutputDerivativeOrder="0"
    canBeInstantiatedOnlyOncePerProcess="false" providesDirectionalDerivatives="false" providesAdjointDerivatives="false"/>
  <UnitDefinitions>
    <Unit name="rad"><BaseUnit rad="1"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
    <Unit name="1"><BaseUnit/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="rad/s"><BaseUnit rad="1" s="-1"/></Unit>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="kg.m2"><BaseUnit kg="1" m="2"/></Unit>
    <Unit name="N/rad"><BaseUnit kg="1" m="1" s="-2" rad="-1"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logStatusError" description="errors, e.g. an invalid parameter (always logged)"/>
    <Category name="logStatusWarning" description="warnings"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.02"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" unit="s" description="simulation time"/>
    <Float64 name="delta_cmd" valueReference="1" description="road-wheel angle command, positive left (acts directly when the actuator is off)" causality="input" variability="continuous" unit="rad" start="0"/>
    <Float64 name="ax_cmd" valueReference="2" description="longitudinal traction demand per unit mass" causality="input" variability="continuous" unit="m/s2" start="0"/>
    <Float64 name="Cf_scale" valueReference="3" description="front cornering-stiffness multiplier (&gt; 0)" causality="input" variability="continuous" unit="1" start="1"/>
    <Float64 name="Cr_scale" valueReference="4" description="rear cornering-stiffness multiplier (&gt; 0)" causality="input" variability="continuous" unit="1" start="1"/>
    <Float64 name="mu_f_scale" valueReference="5" description="front friction-coefficient multiplier (&gt; 0)" causality="input" variability="continuous" unit="1" start="1"/>
    <Float64 name="mu_r_scale" valueReference="6" description="rear friction-coefficient multiplier (&gt; 0)" causality="input" variability="continuous" unit="1" start="1"/>
    <Float64 name="Rmu_f_scale" valueReference="7" description="front friction-ratio multiplier (&gt; 0)" causality="input" variability="continuous" unit="1" start="1"/>
    <Float64 name="Rmu_r_scale" valueReference="8" description="rear friction-ratio multiplier (&gt; 0)" causality="input" variability="continuous" unit="1" start="1"/>
    <Float64 name="X" valueReference="10" description="global position x of the CG" causality="output" variability="continuous" initial="calculated" unit="m"/>
    <Float64 name="Y" valueReference="11" description="global position y of the CG" causality="output" variability="continuous" initial="calculated" unit="m"/>
    <Float64 name="psi" valueReference="12" description="heading (yaw angle) from global X, positive left" causality="output" variability="continuous" initial="calculated" unit="rad"/>
    <Float64 name="vx" valueReference="13" description="longitudinal velocity (body x)" causality="output" variability="continuous" initial="calculated" unit="m/s"/>
    <Float64 name="vy" valueReference="14" description="lateral velocity (body y, positive left)" causality="output" variability="continuous" initial="calculated" unit="m/s"/>
    <Float64 name="r" valueReference="15" description="yaw rate, positive left" causality="output" variability="continuous" initial="calculated" unit="rad/s"/>
    <Float64 name="ay" valueReference="16" description="lateral acceleration (body y) = (Fyf cos(delta) + Fyr)/m" causality="output" variability="continuous" initial="calculated" unit="m/s2"/>
    <Float64 name="beta" valueReference="17" description="sideslip angle at the CG atan2(vy, max(vx, vx_min))" causality="output" variability="continuous" initial="calculated" unit="rad"/>
    <Float64 name="alpha_f" valueReference="18" description="front slip angle" causality="output" variability="continuous" initial="calculated" unit="rad"/>
    <Float64 name="alpha_r" valueReference="19" description="rear slip angle" causality="output" variability="continuous" initial="calculated" unit="rad"/>
    <Float64 name="Fyf" valueReference="20" description="front axle lateral force (tire axes)" causality="output" variability="continuous" initial="calculated" unit="N"/>
    <Float64 name="Fyr" valueReference="21" description="rear axle lateral force (tire axes)" causality="output" variability="continuous" initial="calculated" unit="N"/>
    <Float64 name="delta" valueReference="22" description="actual road-wheel angle" causality="output" variability="continuous" initial="calculated" unit="rad"/>
    <Float64 name="Fzf" valueReference="23" description="static front normal load m g b/L" causality="output" variability="continuous" initial="calculated" unit="N"/>
    <Float64 name="Fzr" valueReference="24" description="static rear normal load m g a/L" causality="output" variability="continuous" initial="calculated" unit="N"/>
    <Float64 name="m" valueReference="30" description="vehicle mass (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="kg" start="1231"/>
    <Float64 name="Iz" valueReference="31" description="yaw moment of inertia (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="kg.m2" start="2034.5"/>
    <Float64 name="a" valueReference="32" description="CG to front axle (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="m" start="1.07"/>
    <Float64 name="b" valueReference="33" description="CG to rear axle (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="m" start="1.4"/>
    <Float64 name="Cf" valueReference="34" description="front axle cornering stiffness (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="N/rad" start="100000"/>
    <Float64 name="Cr" valueReference="35" description="rear axle cornering stiffness (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="N/rad" start="130000"/>
    <Float64 name="mu" valueReference="36" description="tire-road friction coefficient (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="1" start="1"/>
    <Float64 name="Rmu_f" valueReference="37" description="front dynamic/static friction ratio, in (0, 1]" causality="parameter" variability="tunable" initial="exact" unit="1" start="0.8"/>
    <Float64 name="Rmu_r" valueReference="38" description="rear dynamic/static friction ratio, in (0, 1]" causality="parameter" variability="tunable" initial="exact" unit="1" start="0.8"/>
    <Float64 name="g" valueReference="39" description="gravitational acceleration (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="m/s2" start="9.81"/>
    <Float64 name="h_int" valueReference="40" description="internal fixed RK4 step, in [1e-7, 0.1] s" causality="parameter" variability="tunable" initial="exact" unit="s" start="0.001"/>
    <Float64 name="vx_min" valueReference="41" description="low-speed regularization: slip angles use max(vx, vx_min) (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="m/s" start="1"/>
    <Boolean name="actuator_enabled" valueReference="42" description="steering actuator on: delta follows delta_cmd through a first-order lag with a rate limit" causality="parameter" variability="fixed" initial="exact" start="false"/>
    <Float64 name="actuator_tau" valueReference="43" description="actuator time constant (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="s" start="0.05"/>
    <Float64 name="actuator_rate_max" valueReference="44" description="actuator road-wheel rate limit (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="rad/s" start="1"/>
    <Float64 name="X0" valueReference="50" description="initial X" causality="parameter" variability="fixed" initial="exact" unit="m" start="0"/>
    <Float64 name="Y0" valueReference="51" description="initial Y" causality="parameter" variability="fixed" initial="exact" unit="m" start="0"/>
    <Float64 name="psi0" valueReference="52" description="initial heading" causality="parameter" variability="fixed" initial="exact" unit="rad" start="0"/>
    <Float64 name="vx0" valueReference="53" description="initial longitudinal velocity (&gt;= 0)" causality="parameter" variability="fixed" initial="exact" unit="m/s" start="10"/>
    <Float64 name="vy0" valueReference="54" description="initial lateral velocity" causality="parameter" variability="fixed" initial="exact" unit="m/s" start="0"/>
    <Float64 name="r0" valueReference="55" description="initial yaw rate" causality="parameter" variability="fixed" initial="exact" unit="rad/s" start="0"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="10"/>
    <Output valueReference="11"/>
    <Output valueReference="12"/>
    <Output valueReference="13"/>
    <Output valueReference="14"/>
    <Output valueReference="15"/>
    <Output valueReference="16"/>
    <Output valueReference="17"/>
    <Output valueReference="18"/>
    <Output valueReference="19"/>
    <Output valueReference="20"/>
    <Output valueReference="21"/>
    <Output valueReference="22"/>
    <Output valueReference="23"/>
    <Output valueReference="24"/>
    <InitialUnknown valueReference="10"/>
    <InitialUnknown valueReference="11"/>
    <InitialUnknown valueReference="12"/>
    <InitialUnknown valueReference="13"/>
    <InitialUnknown valueReference="14"/>
    <InitialUnknown valueReference="15"/>
    <InitialUnknown valueReference="16"/>
    <InitialUnknown valueReference="17"/>
    <InitialUnknown valueReference="18"/>
    <InitialUnknown valueReference="19"/>
    <InitialUnknown valueReference="20"/>
    <InitialUnknown valueReference="21"/>
    <InitialUnknown valueReference="22"/>
    <InitialUnknown valueReference="23"/>
    <InitialUnknown valueReference="24"/>
  </ModelStructure>
</fmiModelDescription>
