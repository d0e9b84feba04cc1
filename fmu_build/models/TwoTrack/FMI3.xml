<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="TwoTrack" instantiationToken="{9c4e2a71-3f6b-4d58-b0e2-7a1c5d8f3e26}"
  description="Two-track (four-wheel) vehicle: quasi-static longitudinal and lateral load transfer (CG height, track widths, roll-stiffness distribution), Pacejka Magic Formula lateral tires with load dependence, rear-wheel drive or a front/rear traction split, steering actuator with lag and rate limit (on by default), per-axle tire-parameter scales; ISO 8855 axes, SI units; fixed-step RK4 (h_int) inside each communication step. Higher-fidelity plant for the GCMPC steer-by-wire driver assistance (Massera, Terra, Wolf)."
  generationTool="gcmpc-fmu fmu_build" author="gcmpc-fmu" version="0.1.0" license="BSD-3-Clause"
  variableNamingConvention="flat">
  <CoSimulation modelIdentifier="TwoTrack" canHandleVariableCommunicationStepSize="true"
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
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="1/rad"><BaseUnit rad="-1"/></Unit>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logStatusError" description="errors, e.g. an invalid parameter (always logged)"/>
    <Category name="logStatusWarning" description="warnings"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.02"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" unit="s" description="simulation time"/>
    <Float64 name="delta_cmd" valueReference="1" description="road-wheel angle command, positive left (through the actuator when it is on)" causality="input" variability="continuous" unit="rad" start="0"/>
    <Float64 name="ax_cmd" valueReference="2" description="longitudinal traction demand per unit mass (split front/rear by drive_split_front)" causality="input" variability="continuous" unit="m/s2" start="0"/>
    <Float64 name="Cf_scale" valueReference="3" description="front cornering-stiffness multiplier (scales B; &gt; 0)" causality="input" variability="continuous" unit="1" start="1"/>
    <Float64 name="Cr_scale" valueReference="4" description="rear cornering-stiffness multiplier (scales B; &gt; 0)" causality="input" variability="continuous" unit="1" start="1"/>
    <Float64 name="mu_f_scale" valueReference="5" description="front friction multiplier (scales D, B / mu_scale keeps the stiffness; &gt; 0)" causality="input" variability="continuous" unit="1" start="1"/>
    <Float64 name="mu_r_scale" valueReference="6" description="rear friction multiplier (scales D, B / mu_scale keeps the stiffness; &gt; 0)" causality="input" variability="continuous" unit="1" start="1"/>
    <Float64 name="Rmu_f_scale" valueReference="7" description="front sliding/peak ratio multiplier (through C; &gt; 0)" causality="input" variability="continuous" unit="1" start="1"/>
    <Float64 name="Rmu_r_scale" valueReference="8" description="rear sliding/peak ratio multiplier (through C; &gt; 0)" causality="input" variability="continuous" unit="1" start="1"/>
    <Float64 name="X" valueReference="10" description="global position x of the CG" causality="output" variability="continuous" initial="calculated" unit="m"/>
    <Float64 name="Y" valueReference="11" description="global position y of the CG" causality="output" variability="continuous" initial="calculated" unit="m"/>
    <Float64 name="psi" valueReference="12" description="heading (yaw angle) from global X, positive left" causality="output" variability="continuous" initial="calculated" unit="rad"/>
    <Float64 name="vx" valueReference="13" description="longitudinal velocity (body x)" causality="output" variability="continuous" initial="calculated" unit="m/s"/>
    <Float64 name="vy" valueReference="14" description="lateral velocity at the CG (body y, positive left)" causality="output" variability="continuous" initial="calculated" unit="m/s"/>
    <Float64 name="r" valueReference="15" description="yaw rate, positive left" causality="output" variability="continuous" initial="calculated" unit="rad/s"/>
    <Float64 name="ay" valueReference="16" description="lateral acceleration (body y) = sum of body-y wheel forces / m" causality="output" variability="continuous" initial="calculated" unit="m/s2"/>
    <Float64 name="beta" valueReference="17" description="sideslip angle at the CG atan2(vy, max(vx, vx_min))" causality="output" variability="continuous" initial="calculated" unit="rad"/>
    <Float64 name="alpha_f" valueReference="18" description="front axle slip angle = mean of the front wheels'" causality="output" variability="continuous" initial="calculated" unit="rad"/>
    <Float64 name="alpha_r" valueReference="19" description="rear axle slip angle = mean of the rear wheels'" causality="output" variability="continuous" initial="calculated" unit="rad"/>
    <Float64 name="Fyf" valueReference="20" description="front axle lateral force = sum of the front wheels' (tire axes)" causality="output" variability="continuous" initial="calculated" unit="N"/>
    <Float64 name="Fyr" valueReference="21" description="rear axle lateral force = sum of the rear wheels'" causality="output" variability="continuous" initial="calculated" unit="N"/>
    <Float64 name="delta" valueReference="22" description="actual road-wheel angle" causality="output" variability="continuous" initial="calculated" unit="rad"/>
    <Float64 name="Fzf" valueReference="23" description="front axle normal load (with longitudinal transfer)" causality="output" variability="continuous" initial="calculated" unit="N"/>
    <Float64 name="Fzr" valueReference="24" description="rear axle normal load (with longitudinal transfer)" causality="output" variability="continuous" initial="calculated" unit="N"/>
    <Float64 name="ax" valueReference="25" description="longitudinal acceleration (body x) = sum of body-x wheel forces / m" causality="output" variability="continuous" initial="calculated" unit="m/s2"/>
    <Float64 name="alpha_fl" valueReference="60" description="slip angle of wheel fl" causality="output" variability="continuous" initial="calculated" unit="rad"/>
    <Float64 name="alpha_fr" valueReference="61" description="slip angle of wheel fr" causality="output" variability="continuous" initial="calculated" unit="rad"/>
    <Float64 name="alpha_rl" valueReference="62" description="slip angle of wheel rl" causality="output" variability="continuous" initial="calculated" unit="rad"/>
    <Float64 name="alpha_rr" valueReference="63" description="slip angle of wheel rr" causality="output" variability="continuous" initial="calculated" unit="rad"/>
    <Float64 name="Fy_fl" valueReference="64" description="lateral force of wheel fl (tire axes)" causality="output" variability="continuous" initial="calculated" unit="N"/>
    <Float64 name="Fy_fr" valueReference="65" description="lateral force of wheel fr (tire axes)" causality="output" variability="continuous" initial="calculated" unit="N"/>
    <Float64 name="Fy_rl" valueReference="66" description="lateral force of wheel rl (tire axes)" causality="output" variability="continuous" initial="calculated" unit="N"/>
    <Float64 name="Fy_rr" valueReference="67" description="lateral force of wheel rr (tire axes)" causality="output" variability="continuous" initial="calculated" unit="N"/>
    <Float64 name="Fz_fl" valueReference="68" description="normal load of wheel fl (static + quasi-static transfer, &gt;= 0)" causality="output" variability="continuous" initial="calculated" unit="N"/>
    <Float64 name="Fz_fr" valueReference="69" description="normal load of wheel fr (static + quasi-static transfer, &gt;= 0)" causality="output" variability="continuous" initial="calculated" unit="N"/>
    <Float64 name="Fz_rl" valueReference="70" description="normal load of wheel rl (static + quasi-static transfer, &gt;= 0)" causality="output" variability="continuous" initial="calculated" unit="N"/>
    <Float64 name="Fz_rr" valueReference="71" description="normal load of wheel rr (static + quasi-static transfer, &gt;= 0)" causality="output" variability="continuous" initial="calculated" unit="N"/>
    <Float64 name="m" valueReference="30" description="vehicle mass (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="kg" start="1231"/>
    <Float64 name="Iz" valueReference="31" description="yaw moment of inertia (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="kg.m2" start="2034.5"/>
    <Float64 name="a" valueReference="32" description="CG to front axle (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="m" start="1.07"/>
    <Float64 name="b" valueReference="33" description="CG to rear axle (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="m" start="1.4"/>
    <Float64 name="mu" valueReference="36" description="tire-road friction coefficient (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="1" start="1"/>
    <Float64 name="g" valueReference="39" description="gravitational acceleration (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="m/s2" start="9.81"/>
    <Float64 name="h_int" valueReference="40" description="internal fixed RK4 step of the co-simulation build, in [1e-7, 0.1] s" causality="parameter" variability="tunable" initial="exact" unit="s" start="0.001"/>
    <Float64 name="vx_min" valueReference="41" description="low-speed regularization: wheel slip angles use max(vx_w, vx_min) (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="m/s" start="1"/>
    <Boolean name="actuator_enabled" valueReference="42" description="steering actuator on (default): delta follows delta_cmd through a first-order lag with a rate limit" causality="parameter" variability="fixed" initial="exact" start="true"/>
    <Float64 name="actuator_tau" valueReference="43" description="actuator time constant (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="s" start="0.05"/>
    <Float64 name="actuator_rate_max" valueReference="44" description="actuator road-wheel rate limit (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="rad/s" start="1"/>
    <Float64 name="X0" valueReference="50" description="initial X" causality="parameter" variability="fixed" initial="exact" unit="m" start="0"/>
    <Float64 name="Y0" valueReference="51" description="initial Y" causality="parameter" variability="fixed" initial="exact" unit="m" start="0"/>
    <Float64 name="psi0" valueReference="52" description="initial heading" causality="parameter" variability="fixed" initial="exact" unit="rad" start="0"/>
    <Float64 name="vx0" valueReference="53" description="initial longitudinal velocity (&gt;= 0)" causality="parameter" variability="fixed" initial="exact" unit="m/s" start="10"/>
    <Float64 name="vy0" valueReference="54" description="initial lateral velocity" causality="parameter" variability="fixed" initial="exact" unit="m/s" start="0"/>
    <Float64 name="r0" valueReference="55" description="initial yaw rate" causality="parameter" variability="fixed" initial="exact" unit="rad/s" start="0"/>
    <Float64 name="pB_f" valueReference="80" description="Magic Formula stiffness factor B, front, at nominal load and mu = 1 (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="1/rad" start="15.87256"/>
    <Float64 name="pC_f" valueReference="81" description="Magic Formula shape factor C, front, in (1, 2)" causality="parameter" variability="tunable" initial="exact" unit="1" start="1.127537"/>
    <Float64 name="pD_f" valueReference="82" description="Magic Formula peak factor, front: D = pD mu Fz (1 + pDz dfz) (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="1" start="0.8163265"/>
    <Float64 name="pE_f" valueReference="83" description="Magic Formula curvature factor E, front, in (-10, 1)" causality="parameter" variability="tunable" initial="exact" unit="1" start="-2.834676"/>
    <Float64 name="pB_r" valueReference="84" description="Magic Formula stiffness factor B, rear, at nominal load and mu = 1 (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="1/rad" start="26.99819"/>
    <Float64 name="pC_r" valueReference="85" description="Magic Formula shape factor C, rear, in (1, 2)" causality="parameter" variability="tunable" initial="exact" unit="1" start="1.127537"/>
    <Float64 name="pD_r" valueReference="86" description="Magic Formula peak factor, rear (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="1" start="0.8163265"/>
    <Float64 name="pE_r" valueReference="87" description="Magic Formula curvature factor E, rear, in (-10, 1)" causality="parameter" variability="tunable" initial="exact" unit="1" start="-2.80325"/>
    <Float64 name="pDz_f" valueReference="88" description="load dependence of D, front: (1 + pDz dfz), dfz = (Fz - Fz0)/Fz0, in [-0.5, 0.5]" causality="parameter" variability="tunable" initial="exact" unit="1" start="-0.1"/>
    <Float64 name="pDz_r" valueReference="89" description="load dependence of D, rear, in [-0.5, 0.5]" causality="parameter" variability="tunable" initial="exact" unit="1" start="-0.1"/>
    <Float64 name="pBz_f" valueReference="90" description="load dependence of B, front: (1 + pBz dfz), in [-0.5, 0.5]" causality="parameter" variability="tunable" initial="exact" unit="1" start="-0.2"/>
    <Float64 name="pBz_r" valueReference="91" description="load dependence of B, rear, in [-0.5, 0.5]" causality="parameter" variability="tunable" initial="exact" unit="1" start="-0.2"/>
    <Float64 name="h_cg" valueReference="92" description="CG height above ground (0 = no load transfer), in [0, 2] m" causality="parameter" variability="tunable" initial="exact" unit="m" start="0.5"/>
    <Float64 name="track_f" valueReference="93" description="front track width (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="m" start="1.5"/>
    <Float64 name="track_r" valueReference="94" description="rear track width (&gt; 0)" causality="parameter" variability="tunable" initial="exact" unit="m" start="1.5"/>
    <Float64 name="roll_stiffness_front" valueReference="95" description="front share of the roll stiffness (of the lateral load transfer), in [0, 1]" causality="parameter" variability="tunable" initial="exact" unit="1" start="0.55"/>
    <Float64 name="drive_split_front" valueReference="96" description="front share of the traction force (0 = rear-wheel drive), in [0, 1]" causality="parameter" variability="tunable" initial="exact" unit="1" start="0"/>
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
    <Output valueReference="25"/>
    <Output valueReference="60"/>
    <Output valueReference="61"/>
    <Output valueReference="62"/>
    <Output valueReference="63"/>
    <Output valueReference="64"/>
    <Output valueReference="65"/>
    <Output valueReference="66"/>
    <Output valueReference="67"/>
    <Output valueReference="68"/>
    <Output valueReference="69"/>
    <Output valueReference="70"/>
    <Output valueReference="71"/>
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
    <InitialUnknown valueReference="25"/>
    <InitialUnknown valueReference="60"/>
    <InitialUnknown valueReference="61"/>
    <InitialUnknown valueReference="62"/>
    <InitialUnknown valueReference="63"/>
    <InitialUnknown valueReference="64"/>
    <InitialUnknown valueReference="65"/>
    <InitialUnknown valueReference="66"/>
    <InitialUnknown valueReference="67"/>
    <InitialUnknown valueReference="68"/>
    <InitialUnknown valueReference="69"/>
    <InitialUnknown valueReference="70"/>
    <InitialUnknown valueReference="71"/>
  </ModelStructure>
</fmiModelDescription>
